// The `control` config section: defaults, and located errors for every rule.
#include <gtest/gtest.h>

#include "core/error.hpp"
#include "io/config.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

nlohmann::json base() {
  auto cfg = test::read_json(test::source_path("experiments/value_3d.json"));
  cfg["control"] = {{"initial_states", {{1.0, 0.5, 1.0}}}, {"initial_features", {{1.5, 1.5}}}};
  return cfg;
}

std::string error_of(const nlohmann::json& cfg) {
  try {
    io::parse_config(cfg, "test.json");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(ControlConfig, DefaultsAreResolved) {
  auto cfg = io::parse_config(base(), "test.json");
  const auto& c = cfg.control;
  ASSERT_EQ(c.initial_states.size(), 1u);
  EXPECT_EQ(c.initial_states[0], Eigen::Vector3d(1.0, 0.5, 1.0));
  ASSERT_EQ(c.initial_features.size(), 1u);
  EXPECT_DOUBLE_EQ(c.horizon, 1.5);
  EXPECT_DOUBLE_EQ(c.dt, 0.01);
  EXPECT_TRUE(c.model_file.empty());  // "train"
  EXPECT_EQ(enum_name_list(c.controllers), (std::vector<std::string>{"pinn", "optimal", "zero"}));
  EXPECT_TRUE(c.refine.enabled);
  EXPECT_EQ(cfg.resolved["control"]["refine"]["replications"], 16);
  EXPECT_EQ(cfg.resolved["control"]["horizon"], 1.5);
  // A config without a control section still parses (other commands).
  auto plain = test::read_json(test::source_path("experiments/value_3d.json"));
  EXPECT_TRUE(io::parse_config(plain, "plain.json").control.initial_states.empty());
}

TEST(ControlConfig, ErrorsNamePathValueAndRule) {
  struct Case {
    const char* key;
    nlohmann::json value;
    const char* message;
  };
  const std::vector<Case> cases = {
      {"initial_states", {{1.0, 2.0}}, "control.initial_states[0]: expected 3 entries (system.dim), got 2"},
      {"initial_features", {{1.0, 2.0, 3.0}}, "control.initial_features[0]: expected 2 entries (one per feature), got 3"},
      {"initial_states", {{1.0, "a", 2.0}}, "control.initial_states[0][1]: expected a number"},
      {"dt", 0.07, "control.dt: dt = 0.07 does not divide the horizon 1.5"},
      {"horizon", 2.0, "control.horizon: horizon 2.0 exceeds problem.T = 1.5"},
      {"rollouts", 1, "control.rollouts: expected an integer in [2, "},
      {"controllers", {"pinn", "best"}, "control.controllers[1]: expected \"pinn\", \"optimal\" or \"zero\", got \"best\""},
      {"controllers", {"zero", "zero"}, "control.controllers[1]: listed twice"},
      {"model", "", "control.model: expected \"train\" or the path of a model.pt"},
      {"speed", 3, "control.speed"},
  };
  for (const auto& c : cases) {
    auto cfg = base();
    cfg["control"][c.key] = c.value;
    EXPECT_NE(error_of(cfg).find(c.message), std::string::npos) << c.key << ": " << error_of(cfg);
  }
  const std::vector<Case> refine = {
      {"naive_rollouts", {64, 32}, "control.refine.naive_rollouts[1]: counts must be strictly increasing"},
      {"is_rollouts", {1}, "control.refine.is_rollouts[0]: expected a count in [2, 2^32], got 1"},
      {"window", 0.015, "control.refine.window: window = 0.015 is not a whole number of control.dt = 0.01 steps"},
      {"states", {2}, "control.refine.states[0]: expected an index into the 2 initial states"},
      {"replications", 1, "control.refine.replications: expected an integer in [2, 65535]"},
  };
  for (const auto& c : refine) {
    auto cfg = base();
    cfg["control"]["refine"][c.key] = c.value;
    EXPECT_NE(error_of(cfg).find(c.message), std::string::npos) << c.key << ": " << error_of(cfg);
  }
}

}  // namespace
}  // namespace pirl
