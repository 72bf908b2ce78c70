// End to end: `pirl reference` on the paper's configs.
#include <cmath>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "reference/riccati.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

std::vector<std::vector<std::string>> read_csv(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::vector<std::vector<std::string>> rows;
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    rows.push_back(cells);
  }
  return rows;
}

TEST(CliReference, Value3dWritesRiccatiPhiLabelledByTimeAndHorizon) {
  auto dir = test::fresh_dir("run");
  auto r = test::run_pirl({"reference", test::source_path("experiments/value_3d.json"), "--out", dir.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto rows = read_csv(dir / "reference.csv");
  ASSERT_FALSE(rows.empty());
  EXPECT_EQ(rows[0], (std::vector<std::string>{"xi_1", "xi_2", "t", "horizon", "phi", "V"}));
  ASSERT_EQ(rows.size(), 1u + 16u * 10u * 10u);  // t ∈ {0, 0.1, ..., 1.5} × ξ ∈ {1.1, ..., 2.0}²
  // Per-feature closed forms: ξ1 (α = 2, drift ξ1), ξ2 (α = 1, drift ξ2), costs ½ξ².
  reference::ScalarRiccati f1(1.0, 2.0, 0.5, 0.5), f2(1.0, 1.0, 0.5, 0.5);
  double worst = 0.0;
  bool saw_half = false;
  for (size_t i = 1; i < rows.size(); ++i) {
    ASSERT_EQ(rows[i].size(), 6u);
    const double x1 = std::stod(rows[i][0]), x2 = std::stod(rows[i][1]), t = std::stod(rows[i][2]),
                 h = std::stod(rows[i][3]), phi = std::stod(rows[i][4]), V = std::stod(rows[i][5]);
    EXPECT_NEAR(h, 1.5 - t, 1e-12);
    const double want = f1.cost_to_go(x1, 1.5 - t) + f2.cost_to_go(x2, 1.5 - t);
    worst = std::max({worst, std::abs(V - want), std::abs(phi - std::exp(-want))});
    if (std::abs(t - 0.5) < 1e-12 && std::abs(h - 1.0) < 1e-12) saw_half = true;
  }
  EXPECT_LT(worst, 1e-12);
  EXPECT_TRUE(saw_half);
  auto m = test::read_json(dir / "metrics.json");
  EXPECT_EQ(m["method"], "riccati");
  EXPECT_EQ(m["points"], 1600);
  EXPECT_LT(m["ode_check"].get<double>(), 1e-10);
  EXPECT_TRUE(m.contains("wall_s"));
  EXPECT_TRUE(std::filesystem::exists(dir / "config.resolved.json"));
}

TEST(CliReference, Safety3dWritesSurvivalWithHorizonEqualToT) {
  auto dir = test::fresh_dir("run");
  auto r = test::run_pirl({"reference", test::source_path("experiments/safety_3d.json"), "--out", dir.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto rows = read_csv(dir / "reference.csv");
  EXPECT_EQ(rows[0], (std::vector<std::string>{"xi_1", "xi_2", "t", "horizon", "F"}));
  ASSERT_EQ(rows.size(), 1u + 11u * 11u * 11u);
  for (size_t i = 1; i < rows.size(); ++i) {
    const double t = std::stod(rows[i][2]), h = std::stod(rows[i][3]), F = std::stod(rows[i][4]);
    EXPECT_DOUBLE_EQ(t, h);
    EXPECT_GE(F, -1e-9);
    EXPECT_LE(F, 1.0 + 1e-9);
    if (t == 0.0) EXPECT_DOUBLE_EQ(F, 1.0);
  }
  auto m = test::read_json(dir / "metrics.json");
  EXPECT_EQ(m["method"], "fd_1d_product");
  EXPECT_EQ(m["fd_points"].size(), 2u);
  EXPECT_GT(m["fd_steps"].get<int>(), 0);
}

TEST(CliReference, BadMethodIsAnInputError) {
  auto dir = test::fresh_dir("run");
  auto r = test::run_pirl({"reference", test::source_path("experiments/value_3d.json"), "--out", dir.string(), "-q",
                           "--set", "reference.method=newton"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("reference.method"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "reference.csv"));
}

TEST(CliReference, RiccatiForcedOnSafetyIsAnInputError) {
  auto dir = test::fresh_dir("run");
  auto r = test::run_pirl({"reference", test::source_path("experiments/safety_3d.json"), "--out", dir.string(), "-q",
                           "--set", "reference.method=riccati"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("reference.method"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace pirl
