// The independent full-dimensional check of a trained field: at random
// states x of the full system, many-path Monte Carlo of the full SDE
// (φ(x, t) = E exp(−S) or F(x, t)) against the field at (p(x), t).
//
// Nothing of the reduction enters the Monte Carlo side: it simulates the
// user's f and σ in n dimensions and pays the cost along p(x_t). When
// Assumption 1 fails, φ(x, t) varies on the level sets of p and no field of
// (p(x), t) can follow it, so the check exposes a wrong reduction that the
// grid errors (against the reduced model's own reference) cannot see.
//
// States: ξ drawn uniformly in the field's grid box, a Gaussian offset of
// the lifted point, projected onto the level set {p(x) = ξ} by Gauss–Newton
// minimum-norm steps (Philox stream streams::kFullCheck).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "core/context.hpp"
#include "models/field.hpp"
#include "reduction/reduced_model.hpp"
#include "sampling/options.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::training {

struct FullCheckOptions {
  int64_t states = 0;                 // 0: off
  int64_t paths = 1000;               // full-dimensional paths per state
  double scale = 1.0;                 // std. dev. of the offset before the projection
  std::vector<double> times;          // slices checked (the test slices)
  double T = 1.0;
  reduction::ProblemKind problem = reduction::ProblemKind::value;
  sampling::SimulateOptions simulate; // dt_sim, block, quadrature, bridge of the Monte Carlo
  std::vector<std::pair<double, double>> box;  // the field's grid box, per feature
};

struct FullCheckRow {
  Eigen::VectorXd xi;  // p(x)
  // se: the MC standard error; for safety at least the Agresti–Coull SE,
  // which stays positive where every path survives (or none does).
  double t = 0.0, mc = 0.0, se = 0.0, pinn = 0.0;
};

struct FullCheckSummary {
  int64_t states = 0, paths = 0;
  std::vector<FullCheckRow> rows;   // per state and time
  double abs_err = 0.0, pct_err = 0.0;  // mean |pinn − mc| (and relative, %)
  double within_3se = 0.0;          // fraction of rows with |pinn − mc| ≤ 3 SE
  double max_rel_se = 0.0, median_rel_se = 0.0;  // SE / |mc| (value) or SE (safety)
  double max_abs_se = 0.0;
  double wall_s = 0.0;
  uint64_t seed = 0;
};

FullCheckSummary full_mc_check(models::PinnField& field, const systems::Sde& sde, const systems::FeatureMap& features,
                               const systems::FeatureCost& cost, const FullCheckOptions& options,
                               const RunContext& ctx);

// States on the level sets {p(x) = ξ_r}, for the ξ_r given (count × k).
std::vector<Eigen::VectorXd> states_on_levels(const systems::FeatureMap& features,
                                              const std::vector<Eigen::VectorXd>& xi, double scale, uint64_t seed,
                                              uint64_t stream);

}  // namespace pirl::training
