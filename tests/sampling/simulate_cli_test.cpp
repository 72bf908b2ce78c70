// `pirl simulate` end to end: outputs, determinism across thread counts,
// located input errors, and the dataset CSV reader.
#include <gtest/gtest.h>

#include <fstream>

#include "core/checkpoint.hpp"
#include "core/error.hpp"
#include "io/dataset_csv.hpp"
#include "sampling/sampler_state.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

nlohmann::json small_value_3d() {
  auto j = test::read_json(test::source_path("experiments/value_3d.json"));
  j["grid"]["xi"] = {{{"values", {1.1, 1.6, 2.0}}}, {{"values", {1.2, 1.9}}}};
  j["simulate"] = {{"paths", 200}, {"dt_sim", 0.05}, {"block", 32}};
  return j;
}

TEST(SimulateCli, WritesDatasetMetaMetricsAndIsThreadCountInvariant) {
  for (std::string mode : {"reduced", "full"}) {
    auto dir = test::fresh_dir(mode);
    auto j = small_value_3d();
    j["simulate"]["mode"] = mode;
    auto cfg = test::write_config(dir, "c.json", j);
    auto r1 = test::run_pirl({"simulate", cfg, "--out", (dir / "t1").string(), "--threads", "1", "--seed", "7", "-q"});
    ASSERT_EQ(r1.exit_code, 0) << r1.err;
    auto r2 = test::run_pirl({"simulate", cfg, "--out", (dir / "t2").string(), "--threads", "2", "--seed", "7", "-q"});
    ASSERT_EQ(r2.exit_code, 0) << r2.err;
    const std::string a = test::read_text(dir / "t1" / "dataset.csv"), b = test::read_text(dir / "t2" / "dataset.csv");
    EXPECT_FALSE(a.empty());
    EXPECT_EQ(a, b) << mode << ": --threads 1 and --threads 2 differ";
    auto r3 = test::run_pirl({"simulate", cfg, "--out", (dir / "s8").string(), "--seed", "8", "-q"});
    ASSERT_EQ(r3.exit_code, 0) << r3.err;
    EXPECT_NE(a, test::read_text(dir / "s8" / "dataset.csv")) << "the seed must matter";

    auto d = io::read_dataset_csv(dir / "t1" / "dataset.csv", 2);
    ASSERT_EQ(d.rows.size(), 6u * 16u);
    EXPECT_EQ(d.rows[0].n_paths, 200);
    EXPECT_DOUBLE_EQ(d.rows[0].t, 0.0);
    EXPECT_NEAR(d.rows[0].horizon, 1.5, 1e-12);
    EXPECT_NEAR(d.rows[15].horizon, 0.0, 1e-12);
    auto meta = test::read_json(dir / "t1" / "dataset.meta.json");
    EXPECT_EQ(meta["seed"], 7);
    EXPECT_EQ(meta["estimator"], "path_integral");
    EXPECT_EQ(meta["sampler"], mode);
    EXPECT_DOUBLE_EQ(meta["dt_sim"].get<double>(), 0.05);
    EXPECT_TRUE(meta.contains("wall_s"));
    EXPECT_TRUE(meta.contains("system"));
    auto m = test::read_json(dir / "t1" / "metrics.json");
    EXPECT_EQ(m["paths"], 6 * 200);
    for (const char* key : {"wall_s", "paths_per_s", "normals_per_s", "rng_raw_normals_per_s"})
      EXPECT_GT(m[key].get<double>(), 0.0) << key;
    EXPECT_TRUE(std::filesystem::exists(dir / "t1" / "config.resolved.json"));
  }
}

// The sampler's checkpoint payload: the state round-trips exactly, and bytes
// that are not a state are named as such.
TEST(SamplerState, PayloadRoundTripsAndRejectsInconsistentBytes) {
  sampling::SamplerState st;
  st.units = 3;
  st.horizons = 2;
  st.done = {1, 0, 1};
  for (int i = 0; i < 3 * 2 * 4; ++i) st.moments.push_back(0.1 * i - 1.0 / 3.0);
  const std::string bytes = sampling::sampler_state_bytes(st);
  std::string why;
  auto back = sampling::sampler_state_from_bytes(bytes, &why);
  ASSERT_TRUE(back) << why;
  EXPECT_EQ(back->units, 3);
  EXPECT_EQ(back->horizons, 2);
  EXPECT_EQ(back->done, st.done);
  EXPECT_EQ(back->moments, st.moments);  // bit for bit
  EXPECT_FALSE(sampling::sampler_state_from_bytes(bytes.substr(0, bytes.size() - 1), &why));
  EXPECT_EQ(why, "inconsistent sizes in the sampler state");
  EXPECT_FALSE(sampling::sampler_state_from_bytes("short", &why));
  EXPECT_EQ(why, "truncated sampler state (5 bytes)");
}

// `simulate --resume` reads core/checkpoint's files: one of another kind,
// format version or run is refused with exit 2, naming the file.
TEST(SimulateCli, ResumeRefusesCheckpointsOfAnotherKindVersionOrRun) {
  auto dir = test::fresh_dir("resume_refusals");
  auto cfg = test::write_config(dir, "c.json", small_value_3d());
  const auto out = dir / "out";
  std::filesystem::create_directories(out);
  const auto file = out / "simulate.checkpoint";
  sampling::SamplerState st;
  st.units = 1;
  st.horizons = 1;
  st.done = {0};
  st.moments.assign(4, 0.0);
  const std::string payload = sampling::sampler_state_bytes(st);
  const std::vector<std::pair<CheckpointFormat, std::string>> cases = {
      {{"train", 1}, file.string() + " is a train checkpoint, not a simulate one"},
      {{"simulate", 2}, file.string() + " is a simulate checkpoint of format version 2, this pirl reads version 1"},
      {{"simulate", 1}, file.string() + " belongs to a different run (config, --set or --seed changed)"}};
  for (const auto& [format, message] : cases) {
    std::filesystem::remove(file);
    std::filesystem::remove(previous_checkpoint_path(file));
    CheckpointFile(file, format).save(payload, 12345);
    auto r = test::run_pirl({"simulate", cfg, "--out", out.string(), "--resume", "-q"});
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("--resume: " + message), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(out / "dataset.csv"));
  }
  std::filesystem::remove(file);
  auto none = test::run_pirl({"simulate", cfg, "--out", out.string(), "--resume", "-q"});
  EXPECT_EQ(none.exit_code, 2);
  EXPECT_NE(none.err.find("--resume: no checkpoint in " + out.string()), std::string::npos) << none.err;
}

TEST(SimulateCli, SafetyAndVOutput) {
  auto dir = test::fresh_dir("safety");
  auto j = test::read_json(test::source_path("experiments/safety_3d.json"));
  j["grid"]["xi"] = {{{"values", {1.0, 2.0}}}, {{"values", {1.5}}}};
  j["simulate"] = {{"paths", 500}, {"dt_sim", 0.1}};
  auto r = test::run_pirl({"simulate", test::write_config(dir, "s.json", j), "--out", (dir / "o").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto d = io::read_dataset_csv(dir / "o" / "dataset.csv");
  EXPECT_EQ(d.problem, reduction::ProblemKind::safety);
  for (const auto& row : d.rows) {
    EXPECT_GE(row.value, 0.0);
    EXPECT_LE(row.value, 1.0);
    EXPECT_NEAR(row.horizon, row.t, 1e-12);
  }
  EXPECT_EQ(test::read_json(dir / "o" / "dataset.meta.json")["estimator"], "survival_bridge");

  auto v = small_value_3d();
  v["cost"]["weights"] = {500, 500};
  v["simulate"]["output"] = "V";
  auto rv = test::run_pirl({"simulate", test::write_config(dir, "v.json", v), "--out", (dir / "v").string(), "-q"});
  ASSERT_EQ(rv.exit_code, 0) << rv.err;
  auto dv = io::read_dataset_csv(dir / "v" / "dataset.csv");
  // In memory a V dataset holds φ̄ = exp(−V̄) like every dataset, and V̄ as −log_value.
  for (const auto& row : dv.rows) {
    EXPECT_TRUE(std::isfinite(row.log_value));
    EXPECT_LT(row.log_value, 0.0);  // V̄ > 0
    EXPECT_EQ(row.value, std::exp(row.log_value));
  }
  EXPECT_GT(-dv.rows[0].log_value, 300.0);
}

void expect_input_error(const nlohmann::json& j, const std::string& needle, const std::vector<std::string>& extra = {}) {
  auto dir = test::fresh_dir("bad");
  std::vector<std::string> args = {"simulate", test::write_config(dir, "bad.json", j), "--out", (dir / "o").string(), "-q"};
  args.insert(args.end(), extra.begin(), extra.end());
  auto r = test::run_pirl(args);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << "stderr: " << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "o" / "dataset.csv"));
}

TEST(SimulateCli, BadInputExitsTwoWithLocatedMessages) {
  auto j = small_value_3d();
  j["simulate"]["paths"] = 0;
  expect_input_error(j, "simulate.paths: expected an integer in [2,");

  j = small_value_3d();
  j["simulate"]["dt_sim"] = 0.2;
  expect_input_error(j, "simulate.dt_sim: dt_sim = 0.2 exceeds the data grid's dt = 0.1");

  j = small_value_3d();
  j["simulate"]["dt_sim"] = 0.03;
  expect_input_error(j, "simulate.dt_sim: dt_sim = 0.03 must divide");

  // Squared-norm features take values in [0, inf).
  j = small_value_3d();
  j["features"] = {{"type", "squared_norm"}, {"ranges", {{0, 1}, {2, 2}}}};
  j["grid"]["xi"] = {{{"values", {-0.5, 1.0}}}, {{"values", {1.0}}}};
  expect_input_error(j, "grid.xi[0]");
  expect_input_error(j, "outside the feature's range");

  j = small_value_3d();
  j["simulate"]["mode"] = "full";
  j["simulate"]["lift"] = "state";
  j["simulate"]["lift_state"] = {1.0, 2.0};
  expect_input_error(j, "simulate.lift_state: expected 3 entries, got 2");

  j = small_value_3d();
  j["simulate"]["mode"] = "full";
  j["simulate"]["states"] = {{1.0, 2.0, 3.0}, {1.0, 2.0}};
  expect_input_error(j, "simulate.states");

  j = small_value_3d();
  j["simulate"]["states"] = {{1.0, 2.0, 3.0}};
  expect_input_error(j, "simulate.states: explicit start states need mode \"full\"");

  j = small_value_3d();
  j["simulate"]["bogus"] = 1;
  expect_input_error(j, "simulate.bogus");
}

TEST(SimulateCli, ExplicitStartStates) {
  auto dir = test::fresh_dir("states");
  auto j = small_value_3d();
  j["simulate"]["mode"] = "full";
  j["simulate"]["states"] = {{1.0, 0.5, 1.2}, {0.0, 2.0, -1.0}};
  auto r = test::run_pirl({"simulate", test::write_config(dir, "c.json", j), "--out", (dir / "o").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto d = io::read_dataset_csv(dir / "o" / "dataset.csv", 2);
  ASSERT_EQ(d.rows.size(), 2u * 16u);
  EXPECT_DOUBLE_EQ(d.rows[0].xi[0], 1.5);
  EXPECT_DOUBLE_EQ(d.rows[0].xi[1], 1.2);
  EXPECT_DOUBLE_EQ(d.rows[16].xi[0], 2.0);
  EXPECT_DOUBLE_EQ(d.rows[16].xi[1], -1.0);
}

TEST(SimulateCli, SampleComplexityErrorFallsWithPaths) {
  auto dir = test::fresh_dir("sc");
  auto j = test::read_json(test::source_path("experiments/value_3d_code.json"));
  j["simulate"] = {{"dt_sim", 0.01}, {"sample_complexity", {{"paths", {16, 4096}}, {"modes", {"reduced", "full"}}}}};
  auto r = test::run_pirl({"simulate", test::write_config(dir, "c.json", j), "--out", (dir / "o").string(),
                           "--sample-complexity", "--threads", "2", "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "o" / "metrics.json");
  EXPECT_DOUBLE_EQ(m["t"].get<double>(), 0.5);
  ASSERT_EQ(m["results"].size(), 4u);
  for (int i : {0, 2}) {
    const double small = m["results"][i]["pct_err"], large = m["results"][i + 1]["pct_err"];
    // 256x the paths: the error falls by ~16x; assert at least 3x.
    EXPECT_LT(large * 3, small) << m["results"][i]["mode"];
    EXPECT_LT(large, 10.0);
  }
  EXPECT_EQ(test::read_text(dir / "o" / "sample_complexity.csv").rfind("mode,n_paths,pct_err,abs_err\n", 0), 0u);
}

void expect_csv_error(const std::string& text, const std::string& needle, int k = -1) {
  auto dir = test::fresh_dir("csv");
  auto p = dir / "d.csv";
  std::ofstream(p) << text;
  try {
    io::read_dataset_csv(p, k);
    ADD_FAILURE() << "no error for: " << text;
  } catch (const InputError& e) {
    std::string msg = e.what();
    EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
    EXPECT_NE(msg.find(needle), std::string::npos) << msg;
  }
}

TEST(DatasetCsv, RoundTripAndValidation) {
  sampling::Dataset d;
  d.k = 2;
  d.meta = {{"quantity", "phi"}};
  sampling::DataRow r;
  r.xi = {1.1, 0.1 + 0.2};
  r.t = 0.3;
  r.horizon = 1.2;
  r.value = 0.123456789012345678;
  r.stderr_value = 1e-3 / 3;
  r.n_paths = 1000;
  d.rows = {r, r};
  auto dir = test::fresh_dir("roundtrip");
  io::write_dataset_csv(dir / "dataset.csv", d);
  EXPECT_TRUE(std::filesystem::exists(dir / "dataset.meta.json"));
  auto back = io::read_dataset_csv(dir / "dataset.csv", 2);
  ASSERT_EQ(back.rows.size(), 2u);
  EXPECT_EQ(back.rows[1].xi[1], r.xi[1]);  // 17 digits: exact
  EXPECT_EQ(back.rows[1].value, r.value);
  EXPECT_EQ(back.rows[1].stderr_value, r.stderr_value);
  EXPECT_EQ(back.rows[1].n_paths, 1000);
  EXPECT_NEAR(back.rows[1].log_value, std::log(r.value), 1e-15);

  const std::string h = "xi_1,xi_2,t,horizon,value,stderr,n_paths\n";
  expect_csv_error("xi_1,xi_2,t,value,stderr,n_paths\n1,2,0,0.5,0.1,10\n", ":1: column 4: expected 'horizon'");
  expect_csv_error("xi_1,xi_2,t,horizon,value,stderr\n", ":1: missing column 'n_paths'");
  expect_csv_error(h + "1,2,0,1.5,0.5,0.1,10\n1,2,0.1,1.4,nan,0.1,10\n", ":3: column 5 (value): expected a finite number, got 'nan'");
  expect_csv_error(h + "1,2,0,1.5,0.5,0.1\n", ":2: expected 7 columns, got 6");
  expect_csv_error(h + "1,2,0,1.5,0.5,0.1,2.5\n", ":2: column 7 (n_paths)");
  expect_csv_error(h + "1,2,0,1.5,0.5,0.1,10\n", ":1: expected 3 feature columns (xi_1..xi_3), got 2", 3);
  expect_csv_error("t,horizon,value,stderr,n_paths\n", ":1: column 1: expected feature column 'xi_1'");
}

}  // namespace
}  // namespace pirl
