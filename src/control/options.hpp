// Options of closed-loop control (`control` section of a config).
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "core/enum_names.hpp"

namespace pirl::control {

// The closed-loop controllers (ControlOptions::controllers): u = −σᵀ∇V of
// the PINN, the exact LQ controller, and u = 0.
enum class ControllerKind { pinn, optimal, zero };
constexpr std::array<EnumName<ControllerKind>, 3> enum_names(ControllerKind) {
  return {{{ControllerKind::pinn, "pinn"}, {ControllerKind::optimal, "optimal"}, {ControllerKind::zero, "zero"}}};
}

// Importance-sampling refinement of u* at a state (paper, remark after the
// physics-informed learning section): rollouts under the PINN control û
// against the naive path-integral estimate from uncontrolled rollouts.
struct RefineOptions {
  bool enabled = true;                                    // run it (needs the exact LQ controller for the errors)
  std::vector<int64_t> naive_rollouts = {64, 256, 1024, 4096, 16384};  // N per estimate, uncontrolled (nested)
  std::vector<int64_t> is_rollouts = {64, 256, 1024};     // N per estimate, under û (nested)
  int64_t replications = 16;                              // independent estimates per N (errors, RMSE)
  // The window s − t of the estimator (a whole number of control.dt steps);
  // ≤ 0: one step. Its variance falls like 1/window, its bias grows with it.
  double window = 0.0;
  std::vector<int64_t> states = {0};                      // indices into the initial states
  int64_t block = 256;                                    // rollouts per work unit (one Philox stream each)
};

struct ControlOptions {
  // Start states: explicit full states (n entries each), and/or feature
  // values lifted to states with the minimum-norm lift (FeatureMap::lift).
  std::vector<Eigen::VectorXd> initial_states;
  std::vector<Eigen::VectorXd> initial_features;
  int64_t rollouts = 1000;   // closed-loop rollouts per initial state (the same noise for every controller)
  double dt = 0.01;          // Euler–Maruyama step of the controlled SDE (must divide the horizon)
  double horizon = 0.0;      // simulated span [T − horizon, T]; ≤ 0: the whole [0, T]
  int64_t block = 64;        // rollouts per work unit (one Philox stream each)
  // The path of a TorchScript value model (model.pt), or empty: "train"
  // (reduced MC data on the grid + PINN training with the `simulate` and
  // `train` sections; model.pt lands in the run directory); `--model` overrides.
  std::string model_file;
  std::vector<ControllerKind> controllers = {ControllerKind::pinn, ControllerKind::optimal, ControllerKind::zero};
  int64_t keep_paths = 6;    // feature trajectories kept per controller (first initial state), for the plot
  int64_t histogram_bins = 50;
  RefineOptions refine;
};

}  // namespace pirl::control
