// Options of the Monte Carlo samplers (`simulate` section of a config).
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Dense>

#include "core/enum_names.hpp"

namespace pirl::sampling {

// Monte Carlo of the reduced ξ-process, or of the full n-dimensional SDE.
enum class SimulateMode { reduced, full };
constexpr std::array<EnumName<SimulateMode>, 2> enum_names(SimulateMode) {
  return {{{SimulateMode::reduced, "reduced"}, {SimulateMode::full, "full"}}};
}

// Start states of full runs (SimulateOptions::lift).
enum class Lift { min_norm, state };
constexpr std::array<EnumName<Lift>, 2> enum_names(Lift) {
  return {{{Lift::min_norm, "min_norm"}, {Lift::state, "state"}}};
}

// Running-cost quadrature along a path (SimulateOptions::quadrature).
enum class Quadrature { trapezoid, left };
constexpr std::array<EnumName<Quadrature>, 2> enum_names(Quadrature) {
  return {{{Quadrature::trapezoid, "trapezoid"}, {Quadrature::left, "left"}}};
}

// The dataset's value column of value problems (SimulateOptions::output).
enum class ValueColumn { phi, V };
constexpr std::array<EnumName<ValueColumn>, 2> enum_names(ValueColumn) {
  return {{{ValueColumn::phi, "phi"}, {ValueColumn::V, "V"}}};
}

// `pirl simulate --sample-complexity`: error against the exact reference as a
// function of the number of paths per start point.
struct SampleComplexityOptions {
  std::vector<int64_t> paths = {10, 100, 1000, 10000};  // path counts to try (each ≥ 2)
  std::vector<SimulateMode> modes = {SimulateMode::full, SimulateMode::reduced};  // MC without / with reduction
  double t = -1.0;  // the time slice compared (on the t grid); < 0: evaluate.test_t[0]
};

struct SimulateOptions {
  using Mode = SimulateMode;
  Mode mode = Mode::reduced;
  int64_t paths = 1000;           // paths per start point (≥ 2, for a standard error)
  double dt_sim = 0.01;           // Euler–Maruyama step; must divide the data grid's dt
  bool bridge = true;             // Brownian-bridge correction of barrier crossings (safety)
  int64_t block = 64;             // paths per work unit (one RNG stream each)
  // Start states for full runs: "min_norm" lift of each ξ, or the given state
  // x0 shifted along the feature directions so that p(x) = ξ.
  Lift lift = Lift::min_norm;
  Eigen::VectorXd lift_state;     // used when lift == Lift::state
  std::vector<Eigen::VectorXd> states;  // explicit full-dimensional start states (replace the grid)
  // Running-cost quadrature along a path: "trapezoid" (½(r_k + r_{k+1}) dt)
  // or "left" (r_k dt, the Itô sum).
  Quadrature quadrature = Quadrature::trapezoid;
  // The dataset's value column for value problems: "phi" (φ̄ = E e^{-S}) or
  // "V" (V̄ = −log φ̄, finite where φ̄ underflows; delta-method standard error).
  ValueColumn output = ValueColumn::phi;
  SampleComplexityOptions sample_complexity;
};

}  // namespace pirl::sampling
