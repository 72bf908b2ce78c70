// `pirl run` end to end on a tiny budget: every stage's output is present and
// well-formed, and the errors are finite and sane.
#include <cmath>

#include <gtest/gtest.h>

#include "support/test_support.hpp"

namespace pirl {
namespace {

std::vector<std::string> tiny(const std::string& config, const std::filesystem::path& out) {
  return {"run", test::source_path(config), "--out", out.string(), "-q",
          "--set", "simulate.paths=200", "--set", "simulate.dt_sim=0.02",
          "--set", "train.adam_steps=300", "--set", "train.lbfgs_steps=50", "--set", "train.collocation=200"};
}

TEST(CliRun, QuickstartPipelineWritesEveryOutput) {
  auto dir = test::fresh_dir("qs");
  auto r = test::run_pirl(tiny("experiments/quickstart.json", dir));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"config.resolved.json", "metrics.json", "reduced_model.json", "reference.csv", "dataset.csv",
                        "model.pt", "loss_history.csv", "report.md"})
    EXPECT_TRUE(std::filesystem::exists(dir / f)) << f;
  auto m = test::read_json(dir / "metrics.json");
  EXPECT_TRUE(m["exact"].get<bool>());
  EXPECT_EQ(m["reference"]["method"], "riccati");
  double pct = m["test"]["pct_err"].get<double>();
  EXPECT_TRUE(std::isfinite(pct));
  EXPECT_LT(pct, 50.0);  // a 350-step model is rough, but not garbage
  EXPECT_TRUE(std::isfinite(m["mc"]["test"]["pct_err"].get<double>()));
  EXPECT_EQ(m["simulate"]["paths_per_start"], 200);
  std::string report = test::read_text(dir / "report.md");
  EXPECT_NE(report.find("Assumption 1 **holds**"), std::string::npos);
  EXPECT_NE(report.find("| t = 0.5 (test) | 1 |"), std::string::npos);  // slice labelled by t and horizon
  if (m["plots"].size() > 0) {  // gnuplot present
    EXPECT_TRUE(std::filesystem::exists(dir / "surface_t0.5.png"));
    EXPECT_TRUE(std::filesystem::exists(dir / "loss.png"));
    EXPECT_TRUE(std::filesystem::exists(dir / "error_vs_t.png"));
  }
}

TEST(CliRun, SafetyPipelineRuns) {
  auto dir = test::fresh_dir("safety");
  auto r = test::run_pirl(tiny("experiments/safety_3d.json", dir));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "metrics.json");
  EXPECT_TRUE(std::isfinite(m["test"]["abs_err"].get<double>()));
  EXPECT_LT(m["test"]["abs_err"].get<double>(), 0.2);
  EXPECT_NE(m["reference"]["method"].get<std::string>().find("fd"), std::string::npos);
}

TEST(CliRun, BadInputLeavesNoResults) {
  auto dir = test::fresh_dir("bad");
  auto args = tiny("experiments/quickstart.json", dir);
  args.push_back("--set");
  args.push_back("train.hidden=[32,0,32]");
  auto r = test::run_pirl(args);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("train.hidden[1]"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "metrics.json"));
  EXPECT_FALSE(std::filesystem::exists(dir / "model.pt"));
}

}  // namespace
}  // namespace pirl
