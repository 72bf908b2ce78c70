// Comparison-theorem reduction (paper, "Comparison Theorem for Feature
// Identification"): for each feature p_i,
//   a_i(x) = ∇p_iᵀ σσᵀ ∇p_i,
//   a_i(x) b_i(x) = A^U p_i(x) = ∇p_i · f(x) + ½ Tr(∇²p_i σσᵀ),
// sampled on level sets {x : p_i(x) = ξ}. Assumption 1 holds when a_i and
// a_i b_i do not vary on each level set; then α_i(ξ) = a_i, α_iβ_i(ξ) = a_i b_i.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/context.hpp"
#include "core/enum_names.hpp"
#include "reduction/reduced_model.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::reduction {

struct ReductionOptions {
  enum class Method { automatic, closed_form, autograd };
  Method method = Method::automatic;  // automatic: closed form for linear p, else autograd
  int samples_per_level = 64;    // states sampled on each level set
  double sample_scale = 1.0;     // std. dev. of the random offset before projecting onto the level set
  double tolerance = 1e-6;       // relative spread (and cross-diffusion) below which Assumption 1 holds
  double fit_tolerance = 1e-6;   // relative residual below which a constant / affine fit is accepted
  // How α_i and α_iβ_i are fitted: automatic, the simplest of constant /
  // affine / table within fit_tolerance, or the kind named.
  // chebyshev: the level sets are the Chebyshev points of the grid's range
  // widened by chebyshev_extend grid widths on each side (clipped to the
  // feature's natural range), and α_i, α_iβ_i are constant or affine within
  // fit_tolerance, else the Chebyshev interpolant through those points.
  enum class Fit { automatic, constant, affine, table, chebyshev };
  Fit fit = Fit::automatic;
  int chebyshev_points = 33;
  double chebyshev_extend = 1.0;
  int projection_iters = 50;     // Newton steps onto a nonlinear level set
  // `pirl run` refuses a reduction for which Assumption 1 fails unless this
  // is set; then it proceeds with the fitted (inexact) model and its report
  // flags every number as coming from it.
  bool allow_inexact = false;
};
constexpr std::array<EnumName<ReductionOptions::Method>, 3> enum_names(ReductionOptions::Method) {
  using M = ReductionOptions::Method;
  return {{{M::automatic, "auto"}, {M::closed_form, "closed_form"}, {M::autograd, "autograd"}}};
}
constexpr std::array<EnumName<ReductionOptions::Fit>, 5> enum_names(ReductionOptions::Fit) {
  using F = ReductionOptions::Fit;
  return {{{F::automatic, "auto"},
           {F::constant, "constant"},
           {F::affine, "affine"},
           {F::table, "table"},
           {F::chebyshev, "chebyshev"}}};
}

// a_i and a_i b_i on one level set.
struct LevelStats {
  double xi = 0.0;
  double a_mean = 0.0, a_min = 0.0, a_max = 0.0;
  double drift_mean = 0.0, drift_min = 0.0, drift_max = 0.0;
  double projection_err = 0.0;  // max |p_i(x) - ξ| of the sampled states
};

struct FeatureReport {
  std::vector<LevelStats> levels;
  double spread_a = 0.0;      // max_ξ (a⁺ - a⁻) / max_ξ |ā|
  double spread_drift = 0.0;  // max_ξ ((ab)⁺ - (ab)⁻) / max_ξ |ab̄| (absolute when that is ~0)
  double min_a = 0.0;         // Assumption 2 needs a > 0
  // Linear p and linear f: Aᵀw_i must be parallel to w_i; relative residual.
  bool closed_form = false;
  double closed_form_residual = 0.0;
};

struct ReductionSummary {
  ReducedModel model;
  std::vector<FeatureReport> features;
  std::string method;       // "closed_form" or "autograd"
  double tolerance = 0.0;
  int64_t states_sampled = 0;
  uint64_t seed = 0;
  double wall_s = 0.0;
  std::vector<std::string> notes;  // why a reduction is not exact, etc.
};

// `levels[i]` are the ξ values at which the level sets of p_i are sampled.
ReductionSummary reduce(const systems::Sde& sde, const systems::FeatureMap& features,
                        const systems::FeatureCost& cost, ProblemKind problem,
                        const std::vector<std::vector<double>>& levels,
                        const ReductionOptions& options, const RunContext& ctx);

// Fits y(ξ) by the simplest of constant / affine / table whose relative
// residual is within tolerance (automatic), or by the requested kind.
Fit1D fit_function(const std::vector<double>& xi, const std::vector<double>& y, ReductionOptions::Fit kind,
                   double tolerance);

}  // namespace pirl::reduction
