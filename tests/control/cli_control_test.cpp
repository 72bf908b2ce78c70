// `pirl control` end to end on a tiny budget: located input errors (exit 2),
// every output present, the numbers sane, and --model reproducing the
// in-pipeline model's result exactly.
#include <cmath>

#include <gtest/gtest.h>

#include "support/test_support.hpp"

namespace pirl {
namespace {

nlohmann::json tiny_config() {
  auto cfg = test::read_json(test::source_path("experiments/value_3d.json"));
  cfg["name"] = "control_tiny";
  cfg["grid"]["xi"] = {{{"min", -2.0}, {"max", 2.0}, {"step", 1.0}}, {{"min", -2.0}, {"max", 2.0}, {"step", 1.0}}};
  cfg["simulate"] = {{"paths", 200}, {"dt_sim", 0.02}};
  cfg["train"] = {{"adam_steps", 200}, {"lbfgs_steps", 0}, {"collocation", 200}, {"derivatives", "auto"}};
  cfg["control"] = {{"initial_features", {{1.5, 1.0}}},
                    {"rollouts", 200},
                    {"dt", 0.05},
                    {"refine", {{"naive_rollouts", {32, 128}}, {"is_rollouts", {32}}, {"replications", 4}}}};
  return cfg;
}

TEST(CliControl, BadInitialStateDimensionExitsTwo) {
  auto dir = test::fresh_dir("bad");
  auto cfg = tiny_config();
  cfg["control"]["initial_states"] = {{1.0, 2.0}};
  auto path = test::write_config(dir, "bad.json", cfg);
  auto out = dir / "out";
  auto r = test::run_pirl({"control", path, "--out", out.string(), "-q"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("control.initial_states[0]: expected 3 entries (system.dim), got 2"), std::string::npos)
      << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "metrics.json"));
  r = test::run_pirl({"control", path, "--out", out.string(), "-q", "--set", "control.initial_states=[[1,2,3]]",
                      "--model", (dir / "missing.pt").string()});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--model: cannot open model file"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "metrics.json"));
}

TEST(CliControl, TinyPipelineTrainsControlsAndRefines) {
  auto dir = test::fresh_dir("tiny");
  auto path = test::write_config(dir, "tiny.json", tiny_config());
  auto out = dir / "run";
  auto r = test::run_pirl({"control", path, "--out", out.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"config.resolved.json", "metrics.json", "model.pt", "control_costs.csv"})
    EXPECT_TRUE(std::filesystem::exists(out / f)) << f;
  auto m = test::read_json(out / "metrics.json");
  const auto& c = m["cost"];
  for (const char* k : {"pinn", "optimal", "zero"}) {
    ASSERT_TRUE(c.contains(k)) << k;
    EXPECT_TRUE(std::isfinite(c[k]["mean"].get<double>()));
    EXPECT_GT(c[k]["se"].get<double>(), 0.0);
    EXPECT_EQ(c[k]["rollouts"], 200);
  }
  EXPECT_TRUE(std::isfinite(c["pinn_gap_pct"].get<double>()));
  EXPECT_GT(c["zero"]["mean"].get<double>(), c["optimal"]["mean"].get<double>());
  // The realised optimal cost against the exact value (dt = 0.05 leaves a
  // small Euler bias; 200 rollouts give an SE of a few percent).
  EXPECT_NEAR(c["optimal"]["mean"].get<double>(), c["riccati_value"].get<double>(),
              4 * c["optimal"]["se"].get<double>() + 0.03 * c["riccati_value"].get<double>());
  EXPECT_EQ(m["model"]["source"], "train");
  EXPECT_TRUE(m["model"]["log_space"].get<bool>());
  ASSERT_EQ(m["refine"]["states"].size(), 1u);
  const auto& rs = m["refine"]["states"][0];
  EXPECT_EQ(rs["naive"]["rollouts"].size(), 2u);
  EXPECT_TRUE(std::isfinite(rs["variance_ratio"].get<double>()));
  EXPECT_EQ(rs["exact_v"].size(), 2u);
  auto resolved = test::read_json(out / "config.resolved.json");
  EXPECT_EQ(resolved["control"]["horizon"], 1.5);
  EXPECT_EQ(resolved["control"]["refine"]["replications"], 4);
  if (m["plots"].size() > 0) {
    EXPECT_TRUE(std::filesystem::exists(out / "cost_hist.png"));
    EXPECT_TRUE(std::filesystem::exists(out / "trajectories_xi1.png"));
    EXPECT_TRUE(std::filesystem::exists(out / "refine_error.png"));
  }

  // The exported model through --model, on two threads: the same costs,
  // rollout for rollout (the TorchScript model runs unoptimised, so its
  // float32 rounding does not depend on which thread evaluates which block).
  auto out2 = dir / "again";
  r = test::run_pirl({"control", path, "--out", out2.string(), "-q", "--model", (out / "model.pt").string(), "--set",
                      "control.refine.enabled=false", "--threads", "2"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m2 = test::read_json(out2 / "metrics.json");
  EXPECT_EQ(m2["model"]["source"], "file");
  EXPECT_EQ(m2["cost"]["pinn"]["mean"].get<double>(), c["pinn"]["mean"].get<double>());
  EXPECT_EQ(m2["cost"]["zero"]["mean"].get<double>(), c["zero"]["mean"].get<double>());
  EXPECT_FALSE(std::filesystem::exists(out2 / "model.pt"));
  EXPECT_EQ(test::read_text(out2 / "control_costs.csv"), test::read_text(out / "control_costs.csv"));
}

}  // namespace
}  // namespace pirl
