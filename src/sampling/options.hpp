// Options of the Monte Carlo samplers (`simulate` section of a config).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>

namespace pirl::sampling {

// `pirl simulate --sample-complexity`: error against the exact reference as a
// function of the number of paths per start point.
struct SampleComplexityOptions {
  std::vector<int64_t> paths = {10, 100, 1000, 10000};  // path counts to try (each ≥ 2)
  std::vector<std::string> modes = {"full", "reduced"};  // MC without / with reduction
  double t = -1.0;  // the time slice compared (on the t grid); < 0: evaluate.test_t[0]
};

struct SimulateOptions {
  enum class Mode { reduced, full };
  Mode mode = Mode::reduced;      // reduced ξ-process, or the full n-dimensional SDE
  int64_t paths = 1000;           // paths per start point (≥ 2, for a standard error)
  double dt_sim = 0.01;           // Euler–Maruyama step; must divide the data grid's dt
  bool bridge = true;             // Brownian-bridge correction of barrier crossings (safety)
  int64_t block = 64;             // paths per work unit (one RNG stream each)
  // Start states for full runs: "min_norm" lift of each ξ, or the given state
  // x0 shifted along the feature directions so that p(x) = ξ.
  std::string lift = "min_norm";
  Eigen::VectorXd lift_state;     // used when lift == "state"
  std::vector<Eigen::VectorXd> states;  // explicit full-dimensional start states (replace the grid)
  // Running-cost quadrature along a path: "trapezoid" (½(r_k + r_{k+1}) dt)
  // or "left" (r_k dt, the Itô sum).
  std::string quadrature = "trapezoid";
  // The dataset's value column for value problems: "phi" (φ̄ = E e^{-S}) or
  // "V" (V̄ = −log φ̄, finite where φ̄ underflows; delta-method standard error).
  std::string output = "phi";
  SampleComplexityOptions sample_complexity;
};

}  // namespace pirl::sampling
