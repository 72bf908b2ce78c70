// CLI end-to-end: exit codes, help, run directories, atomic outputs.
#include <gtest/gtest.h>

#include "support/test_support.hpp"

namespace pirl {
namespace {

TEST(Cli, UsageAndHelp) {
  auto r = test::run_pirl({});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("usage: pirl <command>"), std::string::npos);
  r = test::run_pirl({"--help"});
  EXPECT_EQ(r.exit_code, 0);
  r = test::run_pirl({"frobnicate"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown command 'frobnicate'"), std::string::npos);
  r = test::run_pirl({"reduce", "--help"});
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("--set"), std::string::npos);
  EXPECT_NE(r.out.find("--threads"), std::string::npos);
}

// pirl bench end to end on tiny cases: the metrics the issue names, both paths
// computing the same first step, and the BLAS held to the bench's thread count
// (OpenBLAS keeps a pool of its own otherwise; core/threads.hpp).
TEST(Cli, BenchTimesBothPathsOnTheGivenThreads) {
  auto dir = test::fresh_dir("bench");
  nlohmann::json b = {{"name", "tiny"}, {"threads", 1}, {"repeats", 1}, {"warmup_steps", 1},
                      {"cases", {{{"name", "a"}, {"points", 70}, {"data_points", 10}, {"k", 2}, {"hidden", {8, 8}},
                                  {"steps", 2}},
                                 {{"name", "b"}, {"points", 40}, {"data_points", 0}, {"k", 1}, {"hidden", {5}},
                                  {"activation", "sin"}, {"dtype", "float64"}, {"steps", 2}},
                                 {{"name", "c"}, {"points", 70}, {"data_points", 10}, {"k", 2}, {"hidden", {8, 8}},
                                  {"dtype", "float64"}, {"steps", 2}, {"second_order", "diagonal"}},
                                 {{"name", "d"}, {"points", 70}, {"data_points", 10}, {"k", 2}, {"hidden", {8, 8}},
                                  {"dtype", "float64"}, {"steps", 2}, {"second_order", "weighted"}}}}};
  auto r = test::run_pirl({"bench", test::write_config(dir, "bench.json", b), "--out", (dir / "out").string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "out" / "metrics.json");
  EXPECT_EQ(m["threads"].get<int>(), 1);
  const int blas = m["blas_threads"].get<int>();
  EXPECT_TRUE(blas == 1 || blas == -1) << blas;  // -1: a BLAS other than OpenBLAS
  ASSERT_EQ(m["cases"].size(), 4u);
  EXPECT_EQ(m["cases"][0]["second_order"], "generator");
  EXPECT_EQ(m["cases"][2]["second_order"], "diagonal");
  EXPECT_EQ(m["cases"][3]["second_order"], "weighted");
  // Streams for k = 2: diagonal 6, weighted 5, generator 4 (no t stream).
  const double f_gen = m["cases"][0]["flops_per_step"].get<double>();
  EXPECT_DOUBLE_EQ(m["cases"][2]["flops_per_step"].get<double>(), f_gen * 6 / 4);
  EXPECT_DOUBLE_EQ(m["cases"][3]["flops_per_step"].get<double>(), f_gen * 5 / 4);
  for (const auto& c : m["cases"]) {
    for (const char* key : {"autograd_ms", "jet_ms", "speedup", "jet_gflops"}) {
      ASSERT_TRUE(c.contains(key)) << key;
      EXPECT_GT(c[key].get<double>(), 0.0) << key;
    }
    EXPECT_NEAR(c["speedup"].get<double>(), c["autograd_ms"].get<double>() / c["jet_ms"].get<double>(), 1e-12);
    // Same network, same data: the first losses agree to rounding.
    EXPECT_LT(c["first_loss_rel_diff"].get<double>(), c["dtype"] == "float64" ? 1e-12 : 1e-5);
  }
  EXPECT_NE(r.out.find("BLAS threads"), std::string::npos) << r.out;
}

TEST(Cli, ReduceThousandDimensionalSystem) {
  auto dir = test::fresh_dir("run");
  auto r = test::run_pirl({"reduce", test::source_path("experiments/value_1000d.json"), "--out", dir.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "metrics.json");
  EXPECT_TRUE(m["exact"].get<bool>());
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(m["features"][i]["alpha"]["kind"], "constant");
    EXPECT_NEAR(m["features"][i]["alpha"]["value"].get<double>(), 500.0, 1e-9);
    EXPECT_EQ(m["features"][i]["drift"]["kind"], "affine");
    EXPECT_NEAR(m["features"][i]["drift"]["slope"].get<double>(), 1.1, 1e-9);
    EXPECT_TRUE(m["features"][i]["drift"].contains("spread"));
  }
  auto c = test::read_json(dir / "config.resolved.json");
  EXPECT_EQ(c["run"]["seed"], 1);
  EXPECT_EQ(c["run"]["command"], "reduce");
  EXPECT_EQ(c["system"]["dim"], 1000);
  EXPECT_TRUE(std::filesystem::exists(dir / "reduced_model.json"));
}

TEST(Cli, BadConfigExitsTwoAndWritesNothing) {
  auto dir = test::fresh_dir("bad");
  auto cfg = test::read_json(test::source_path("experiments/value_3d.json"));
  cfg["system"]["drift"]["A"]["dense"] = {{1, 0}, {0, 1}, {0, 0}};
  auto path = test::write_config(dir, "bad.json", cfg);
  auto out = dir / "out";
  auto r = test::run_pirl({"reduce", path, "--out", out.string()});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("system.drift.A.dense: expected 3x3, got 3x2"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "metrics.json"));
  r = test::run_pirl({"reduce", (dir / "missing.json").string()});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("cannot open file"), std::string::npos);
  r = test::run_pirl({"reduce", test::source_path("experiments/value_3d.json"), "--threads", "0"});
  EXPECT_EQ(r.exit_code, 2);
  r = test::run_pirl({"reduce", test::source_path("experiments/value_3d.json"), "--set", "grid.t.step=-1",
                      "--out", out.string()});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("grid.t.step: expected a positive number, got -1"), std::string::npos) << r.err;
}

TEST(Cli, NonExactReductionIsReported) {
  auto dir = test::fresh_dir("nonexact");
  auto r = test::run_pirl({"reduce", test::source_path("experiments/value_3d.json"), "--set",
                           "system.drift.A.dense=[[1,0,1],[0,2,-1],[0,0,1]]", "--out", dir.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_FALSE(test::read_json(dir / "metrics.json")["exact"].get<bool>());
  EXPECT_NE(r.out.find("exact: false"), std::string::npos);
}

}  // namespace
}  // namespace pirl
