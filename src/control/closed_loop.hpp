// Closed-loop simulation of dx = f dt + σ(u dt + dw) under several
// controllers with common random numbers: rollout i from initial state s sees
// the same Brownian increments under every controller, so cost differences
// are measured far more sharply than the costs themselves.
//
// Realised cost of a rollout (Euler–Maruyama, step dt, from t0 to T):
//   Σ_j [½(c(x_j) + c(x_{j+1})) + ½|u_j|²] dt + c_T(x_N),   u_j = u(x_j, t_j),
// with c = r(p(x)) (trapezoid for the state cost, as the sampler; the control
// is held over each step, so its cost is exact for the simulated policy).
// Rollouts are split into blocks of `block`; block b of state s draws from
// Philox stream (seed, control_stream(tag, s, b, 0)), so results do not
// depend on the number of threads.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "control/controllers.hpp"
#include "core/context.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::control {

struct ClosedLoopOptions {
  int64_t rollouts = 1000;  // per initial state (≥ 2)
  double dt = 0.01;         // Euler step; (T − t0)/dt must be whole
  double t0 = 0.0;          // start time
  double T = 1.0;           // final time
  int64_t block = 64;       // rollouts per work unit
  int64_t keep_paths = 6;   // feature trajectories kept per controller, from the first initial state
  // A feature box (e.g. the PINN's training box) whose exits are counted;
  // empty = none. The box bounds the values of `box_features` (null: the
  // features the cost is paid on), e.g. learned features when the cost is
  // the truth's.
  Eigen::VectorXd box_lo, box_hi;
  const systems::FeatureMap* box_features = nullptr;
};

struct RolloutSet {
  std::string controller;
  std::vector<std::vector<double>> cost;  // [initial state][rollout]: realised cost
  std::vector<Eigen::MatrixXd> paths;     // kept trajectories of the features, k × (steps + 1) each
  double control_s = 0.0;                 // time spent evaluating the controller (summed over threads)
  Eigen::VectorXd xi_min, xi_max;         // range of the features over all rollouts and steps
  double outside_fraction = 0.0;          // fraction of visited (rollout, step) states outside the box
};

struct ClosedLoopSummary {
  int64_t states = 0, rollouts = 0, steps = 0, blocks = 0;
  double dt = 0.0, t0 = 0.0, T = 0.0;
  uint64_t seed = 0;
  int threads = 1;
  double wall_s = 0.0;
};

struct ClosedLoopResult {
  std::vector<RolloutSet> sets;  // one per controller, in the order given
  ClosedLoopSummary summary;
};

// Throws InputError for inconsistent inputs (a state of the wrong dimension,
// a step that does not divide the horizon) and RuntimeFailure when a control
// or a cost is not finite.
ClosedLoopResult simulate_closed_loop(const systems::Sde& sde, const systems::FeatureMap& features,
                                      const systems::FeatureCost& cost,
                                      const std::vector<const Controller*>& controllers,
                                      const std::vector<Eigen::VectorXd>& x0, const ClosedLoopOptions& options,
                                      const RunContext& ctx);

// ---------------------------------------------------------------- statistics

// Mean over initial states of the per-state mean cost (each state has the
// same number of rollouts), with its standard error.
struct CostStats {
  double mean = 0.0, se = 0.0;
  double sd = 0.0;  // pooled within-state standard deviation of one rollout's cost
  int64_t n = 0;    // rollouts
};
CostStats cost_stats(const std::vector<std::vector<double>>& cost);

// Relative excess of `a` over `base` from paired (common-noise) rollouts:
// diff = mean(a − base), pct = 100·diff/mean(base); standard errors by the
// delta method, using the covariance of the paired costs.
struct PairedGap {
  double diff = 0.0, diff_se = 0.0;
  double pct = 0.0, pct_se = 0.0;
};
PairedGap paired_gap(const std::vector<std::vector<double>>& a, const std::vector<std::vector<double>>& base);

}  // namespace pirl::control
