// Euler–Maruyama Monte Carlo for the PINN's data and for the paper's
// "MC with and without dimension reduction" baselines.
//
// Value problems (measure Q, uncontrolled): φ̄(ξ, t) = mean exp(−S) with
//   S = ∫₀^h r(ξ_s) ds + r_T(ξ_h), horizon h = T − t,
// averaged in log space. Safety problems (nominal controller in the drift):
// F̄(ξ, t) = fraction of paths that stay in {r ≥ 0} up to horizon h = t,
// optionally with the Brownian-bridge crossing correction.
//
// The dynamics are time-homogeneous, so one path set per start point serves
// every horizon of the time grid: the running cost (or survival weight) is
// read off at each grid horizon. Work is split into (start point, block of
// `block` paths) units; block b of start s draws its normals from the
// Philox stream (seed, s·2³² + b), and block statistics are merged in a fixed
// order, so the output is bit-identical for any number of threads.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "core/context.hpp"
#include "reduction/reduced_model.hpp"
#include "sampling/dataset.hpp"
#include "sampling/options.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::sampling {

struct SamplerSummary {
  std::string sampler;    // "full" or "reduced"
  std::string estimator;  // "path_integral", "survival_discrete" or "survival_bridge"
  int64_t starts = 0;
  int64_t paths_per_start = 0;
  int64_t paths = 0;      // total simulated paths (starts × paths_per_start)
  int64_t blocks = 0;     // RNG work units
  int64_t steps = 0;      // Euler steps per path (the longest horizon / dt_sim)
  int64_t normals = 0;    // standard normals drawn (padding lanes included)
  int64_t horizons = 0;   // grid horizons read off each path
  double dt_sim = 0.0;
  uint64_t seed = 0;
  int threads = 1;
  int ranks = 1;          // processes of a distributed run (each with `threads` workers)
  double wall_s = 0.0;
  double paths_per_s = 0.0;
  double normals_per_s = 0.0;
  int interrupted = 0;     // the signal that stopped the run early (0: it completed)
  int64_t units = 0;       // work units (start point, chunk of blocks) of the run
  int64_t units_done = 0;  // of which complete (resumed ones included)
};

// The work units of a run that finished, with their statistics: what an
// interrupted run saves and a resumed run starts from. A unit's statistics are
// merged in a fixed order, so a resumed run ends bit-identical to an
// uninterrupted one.
struct SamplerState {
  int64_t units = 0;
  int horizons = 0;
  std::vector<uint8_t> done;    // per unit
  std::vector<double> moments;  // per unit and horizon: shift, mean, m2, n
};

struct SamplerControl {
  const SamplerState* resume = nullptr;  // units already done (must match this run's plan)
  SamplerState* state = nullptr;         // receives the units' state (complete or interrupted)
};

// The horizon of each grid time: T − t (value) or t (safety).
std::vector<double> horizons_for(reduction::ProblemKind problem, double T, const std::vector<double>& t_grid);

// Reduced ξ-process dξ_i = α_iβ_i(ξ_i) dt + √α_i(ξ_i) dB_i (independent
// features). Rows: for each start (in order), for each t of t_grid.
Dataset simulate_reduced(const reduction::ReducedModel& model, reduction::ProblemKind problem, double T,
                         const std::vector<Eigen::VectorXd>& xi_starts, const std::vector<double>& t_grid,
                         const SimulateOptions& options, const RunContext& ctx,
                         SamplerSummary* summary = nullptr, const SamplerControl& control = {});

// When ctx.interrupted() becomes nonzero the samplers stop at the next block
// of paths. With control.state set, they return: the summary's `interrupted`
// holds the signal, the dataset's rows hold the paths finished so far (rows
// with fewer than 2 paths are left out) and control.state the finished
// units. Without it they throw Interrupted. A state or path that becomes
// non-finite throws RuntimeFailure naming the step, start point, block and
// feature where it first happened.
//
// Full n-dimensional SDE from explicit start states; the rows' ξ is p(x₀).
// `sde` must already contain the nominal feedback for safety problems
// (Sde::from_options(…, include_nominal = true)).
Dataset simulate_full(const systems::Sde& sde, const systems::FeatureMap& features,
                      const systems::FeatureCost& cost, reduction::ProblemKind problem, double T,
                      const std::vector<Eigen::VectorXd>& x_starts, const std::vector<double>& t_grid,
                      const SimulateOptions& options, const RunContext& ctx, SamplerSummary* summary = nullptr,
                      const SamplerControl& control = {});

}  // namespace pirl::sampling
