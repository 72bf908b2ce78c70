// Numerical guards and extreme-but-valid inputs, end to end (in-process CLI):
// a blow-up is reported where it first happens (exit 1); costs of ~1e3, dt of
// 1e-5, alpha near 0 and n = 10,000 work, or are refused with a clear message.
#include <cmath>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "io/dataset_csv.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

nlohmann::json base() { return test::read_json(test::source_path("tests/data/configs/train_ok.json")); }

test::CliResult pirl(const std::vector<std::string>& args) { return test::run_pirl_in_process(args); }

// reference.csv -> phi (or F) at each (xi..., t) row, keyed by the row's text.
std::map<std::string, double> reference_values(const std::filesystem::path& csv, int k) {
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  std::map<std::string, double> out;
  while (std::getline(in, line)) {
    std::vector<double> v;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) v.push_back(std::stod(c));
    std::ostringstream key;
    key.precision(6);
    for (int i = 0; i <= k; ++i) key << v[size_t(i)] << ",";
    out[key.str()] = v[size_t(k) + 2];
  }
  return out;
}

std::string key_of(const sampling::DataRow& r) {
  std::ostringstream key;
  key.precision(6);
  for (double x : r.xi) key << x << ",";
  key << r.t << ",";
  return key.str();
}

void sampler_blow_up_is_located() {
  auto dir = test::fresh_dir("blowup");
  auto j = base();
  j["system"] = {{"dim", 1}, {"drift", {{"A", {{"dense", {{1e30}}}}}}}};
  j["features"] = {{"type", "linear"}, {"W", {{1.0}}}};
  j["cost"] = {{"weights", {1.0}}};
  j["grid"]["xi"] = {{{"values", {1.0}}}};
  auto r = pirl({"simulate", test::write_config(dir, "c.json", j), "--out", (dir / "o").string(), "-q"});
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("simulate: non-finite value at Euler step"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("of start point 0, path block 0"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("reduce simulate.dt_sim"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "o" / "dataset.csv"));
  // The full-dimensional sampler reports it the same way.
  j["simulate"]["mode"] = "full";
  r = pirl({"simulate", test::write_config(dir, "f.json", j), "--out", (dir / "f").string(), "-q"});
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("non-finite value at Euler step"), std::string::npos) << r.err;
}

void reduction_overflow_is_located() {
  auto dir = test::fresh_dir("reduction");
  auto j = base();
  j["system"]["sigma"] = {{"scalar", 1e200}};
  auto r = pirl({"reduce", test::write_config(dir, "c.json", j), "--out", (dir / "o").string(), "-q"});
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("reduction: non-finite a = inf for feature 1 on the level set xi_1 = 1.1"), std::string::npos)
      << r.err;
}

// Costs of ~1e3: phi = exp(-V) underflows, V does not. The MC data in V form
// is finite; training on it is refused clearly (the PINN fits phi), and so is
// training on exact data.
void costs_of_a_thousand() {
  auto dir = test::fresh_dir("cost1e3");
  auto j = base();
  j["cost"]["weights"] = {300, 300};
  j["simulate"]["output"] = "V";
  auto cfg = test::write_config(dir, "c.json", j);
  auto r = pirl({"simulate", cfg, "--out", (dir / "sim").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto d = io::read_dataset_csv(dir / "sim" / "dataset.csv");
  double vmax = 0;
  for (const auto& row : d.rows) {
    ASSERT_TRUE(std::isfinite(row.log_value));
    vmax = std::max(vmax, -row.log_value);
  }
  EXPECT_GT(vmax, 1000.0);
  r = pirl({"reference", cfg, "--out", (dir / "ref").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "ref" / "metrics.json");
  EXPECT_EQ(m["method"], "riccati");
  r = pirl({"train", cfg, "--data", (dir / "sim" / "dataset.csv").string(), "--out", (dir / "t").string(), "-q"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("underflows for V = "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("dataset.csv:"), std::string::npos) << r.err;
  r = pirl({"train", cfg, "--data", "exact", "--out", (dir / "e").string(), "-q"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("must be > 0"), std::string::npos) << r.err;
}

// dt = 1e-5 (20,000 Euler steps per path): the reduced MC agrees with the
// exact solution within 5 standard errors.
void time_step_of_1e_5() {
  auto dir = test::fresh_dir("dt1e-5");
  auto j = base();
  j["problem"]["T"] = 0.2;
  j["grid"]["t"] = {{"min", 0.0}, {"max", 0.2}, {"step", 0.1}};
  j["simulate"] = {{"paths", 400}, {"dt_sim", 1e-5}};
  j["evaluate"]["test_t"] = {0.1};
  auto cfg = test::write_config(dir, "c.json", j);
  auto r = pirl({"simulate", cfg, "--out", (dir / "sim").string(), "-q", "--threads", "2"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(test::read_json(dir / "sim" / "metrics.json")["steps_per_path"], 20000);
  r = pirl({"reference", cfg, "--out", (dir / "ref").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto ref = reference_values(dir / "ref" / "reference.csv", 2);
  auto d = io::read_dataset_csv(dir / "sim" / "dataset.csv");
  int compared = 0;
  for (const auto& row : d.rows) {
    ASSERT_TRUE(ref.count(key_of(row))) << key_of(row);
    const double exact = ref[key_of(row)];
    if (row.horizon == 0) {
      EXPECT_NEAR(row.value, exact, 1e-12);
      continue;
    }
    EXPECT_NEAR(row.value, exact, 5 * row.stderr_value + 1e-4) << key_of(row);
    ++compared;
  }
  EXPECT_EQ(compared, 16 * 2);
}

// alpha near 0 (sigma = 1e-6: alpha = 2e-12): reduction, MC and reference
// work; the MC paths are nearly deterministic and agree with the exact value.
void alpha_near_zero() {
  auto dir = test::fresh_dir("alpha0");
  auto j = base();
  j["system"]["sigma"] = {{"scalar", 1e-6}};
  j["simulate"] = {{"paths", 16}, {"dt_sim", 1e-3}};
  auto cfg = test::write_config(dir, "c.json", j);
  auto r = pirl({"reduce", cfg, "--out", (dir / "red").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "red" / "metrics.json");
  EXPECT_NEAR(m["features"][0]["alpha"]["value"].get<double>(), 2e-12, 1e-24);
  r = pirl({"simulate", cfg, "--out", (dir / "sim").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = pirl({"reference", cfg, "--out", (dir / "ref").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto ref = reference_values(dir / "ref" / "reference.csv", 2);
  auto d = io::read_dataset_csv(dir / "sim" / "dataset.csv");
  for (const auto& row : d.rows) {
    ASSERT_TRUE(std::isfinite(row.value));
    // The paths are (almost) the deterministic flow dxi = xi dt: Euler's
    // relative error in xi^2 after a horizon h is about h * dt_sim, so V is
    // off by at most ~h * dt_sim * V (bound with a factor 2); the noise
    // (alpha = 2e-12) is far below that.
    const double v_exact = -std::log(ref[key_of(row)]), v_mc = -row.log_value;
    EXPECT_NEAR(v_mc, v_exact, 2 * row.horizon * 1e-3 * v_exact + 1e-9) << key_of(row);
  }
  // The safety problem with alpha near 0: the survival probability of a
  // nearly deterministic path is 0 or 1, and the run says so or works.
  auto s = test::read_json(test::source_path("experiments/safety_3d.json"));
  s["system"]["sigma"] = {{"scalar", 1e-6}};
  s["grid"]["xi"] = {{{"values", {1.0, 1.5}}}, {{"values", {1.0, 1.5}}}};
  s["simulate"] = {{"paths", 64}, {"dt_sim", 0.01}};
  r = pirl({"simulate", test::write_config(dir, "s.json", s), "--out", (dir / "safety").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const auto& row : io::read_dataset_csv(dir / "safety" / "dataset.csv").rows) {
    EXPECT_GE(row.value, 0.0);
    EXPECT_LE(row.value, 1.0);
  }
}

// n = 10,000 with a banded drift and sum features: the closed-form reduction
// is exact (alpha = 5000 per feature) and the full-dimensional MC runs.
void ten_thousand_dimensions() {
  auto dir = test::fresh_dir("n10000");
  auto j = base();
  nlohmann::json banded = {{"blocks", 2}, {"diagonal", 0.5}};
  banded["bands"] = nlohmann::json::array({{{"offset", 1}, {"value", 0.1}}});
  j["system"] = nlohmann::json::object();
  j["system"]["dim"] = 10000;
  j["system"]["drift"]["A"]["banded"] = banded;
  j["system"]["sigma"]["scalar"] = 1.0;
  j["features"] = {{"type", "sum"}, {"ranges", {{0, 4999}, {5000, 9999}}}};
  j["grid"]["xi"] = {{{"values", {1.0, 2.0}}}, {{"values", {1.5}}}};
  j["grid"]["t"] = {{"min", 0.0}, {"max", 1.5}, {"step", 0.5}};
  j["simulate"] = {{"mode", "full"}, {"paths", 32}, {"dt_sim", 0.05}};
  auto cfg = test::write_config(dir, "c.json", j);
  auto r = pirl({"reduce", cfg, "--out", (dir / "red").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "red" / "metrics.json");
  EXPECT_TRUE(m["exact"].get<bool>());
  EXPECT_NEAR(m["features"][0]["alpha"]["value"].get<double>(), 5000.0, 1e-6);
  r = pirl({"simulate", cfg, "--out", (dir / "sim").string(), "-q", "--threads", "2"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto d = io::read_dataset_csv(dir / "sim" / "dataset.csv");
  EXPECT_EQ(d.rows.size(), 2u * 4u);
  for (const auto& row : d.rows) EXPECT_TRUE(std::isfinite(row.log_value));
}

// Grouped into two ctest processes (each pays ~1.7 s of LibTorch start-up).
TEST(NumericalGuards, BlowUpsAreLocatedAndExitOne) {
  {
    SCOPED_TRACE("sampler");
    sampler_blow_up_is_located();
  }
  {
    SCOPED_TRACE("reduction");
    reduction_overflow_is_located();
  }
}

TEST(ExtremeInputs, WorkOrAreRefusedClearly) {
  {
    SCOPED_TRACE("costs of ~1e3");
    costs_of_a_thousand();
  }
  {
    SCOPED_TRACE("dt = 1e-5");
    time_step_of_1e_5();
  }
  {
    SCOPED_TRACE("alpha near 0");
    alpha_near_zero();
  }
  {
    SCOPED_TRACE("n = 10,000");
    ten_thousand_dimensions();
  }
}

}  // namespace
}  // namespace pirl
