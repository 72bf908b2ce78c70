// Options of the Monte Carlo samplers (`simulate` section of a config).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>

namespace pirl::sampling {

struct SimulateOptions {
  enum class Mode { reduced, full };
  Mode mode = Mode::reduced;      // reduced ξ-process, or the full n-dimensional SDE
  int64_t paths = 1000;           // paths per start point
  double dt_sim = 0.01;           // Euler–Maruyama step; must divide the data grid's dt
  bool bridge = true;             // Brownian-bridge correction of barrier crossings (safety)
  int64_t block = 64;             // paths per work unit (one RNG stream each)
  // Start states for full runs: "min_norm" lift of each ξ, or the given state
  // x0 shifted along the feature directions so that p(x) = ξ.
  std::string lift = "min_norm";
  Eigen::VectorXd lift_state;     // used when lift == "state"
  std::vector<Eigen::VectorXd> states;  // explicit full-dimensional start states (optional)
};

}  // namespace pirl::sampling
