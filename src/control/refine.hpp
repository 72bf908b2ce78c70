// Importance-sampling refinement of the optimal control (the paper's remark
// after the physics-informed learning section, after Thijssen & Kappen 2015):
//
//   u*(x, t) − û(x, t) = lim_{s↓t} E_P[e^{−S^û} ∫_t^s dW] / ((s − t) E_P[e^{−S^û}]),
//   S^û = ∫_t^T (c + ½|û|²) dτ + ∫_t^T ûᵀ dW + c(x_T),
//
// with P the law of the process under û. With û = 0 this is the naive
// path-integral estimate of u* from uncontrolled rollouts. Both are
// self-normalised importance-sampling estimates; the closer û is to u*, the
// more uniform the weights e^{−S^û} and the lower the variance.
//
// Discretisation: Euler–Maruyama with step dt from t to T, s − t = `window`
// (whole steps), weights in log space. The estimate is reported in whitened
// feature coordinates v = L⁻¹Gu with G = J_p(x)σ and GGᵀ = LLᵀ (for the
// paper's systems v_i = W_iσu/√α_i, the control as it enters dξ_i): u* lies
// in the span of σᵀJ_pᵀ, so the other m − k components of the estimate are
// pure noise with known mean 0 and are dropped.
//
// A second estimator from the same rollouts subtracts the control variate
// mean(∫dW)/(s − t) (mean zero under P): v̂_cv = v̂ − ȳ. With û = u* the
// weights are constant and v̂_cv is exact, while the paper's v̂ keeps a
// variance of k/(N·window).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "control/controllers.hpp"
#include "control/options.hpp"
#include "core/context.hpp"

namespace pirl::control {

struct RefineCurve {
  std::string sampler;            // "naive" (û = 0) or "importance" (û = guide)
  std::vector<int64_t> rollouts;  // N of each estimate (nested prefixes of one rollout set per replication)
  // |v̂ − v*| over the replications, per N: root mean square, |mean error|, standard deviation.
  std::vector<double> rmse, bias, sd;
  std::vector<double> rmse_cv, bias_cv, sd_cv;  // the control-variate estimator
  // N·Var(v̂) (trace) by the delta method at the largest N, mean over replications:
  // at fixed error ε a sampler needs about sigma2/ε² rollouts.
  double sigma2 = 0.0, sigma2_cv = 0.0;
  double ess_fraction = 0.0;      // mean (Σw)²/(N·Σw²) at the largest N: 1 for uniform weights
  int64_t total_rollouts = 0;
  double wall_s = 0.0;
};

// Rollouts the naive sampler needs for the error ε that the importance
// sampler reaches with is_n rollouts.
struct FixedErrorPoint {
  double eps = 0.0;        // RMSE of the importance sampler at is_n
  int64_t is_n = 0;
  double naive_n = 0.0;    // log-log interpolation on the naive curve; NaN when not bracketed
  double naive_n_fit = 0.0;  // from the naive curve's last point with RMSE ∝ N^{-1/2}
  double ratio = 0.0;      // naive_n / is_n (NaN when not bracketed)
  double ratio_fit = 0.0;  // naive_n_fit / is_n
  std::string how;         // "interpolated" | "naive not reached: extrapolated" | "naive better at its smallest N"
};

struct RefineResult {
  Eigen::VectorXd x, xi;
  double t = 0.0, window = 0.0;
  int64_t steps = 0, window_steps = 0;
  Eigen::VectorXd exact;  // v* in whitened feature coordinates
  Eigen::VectorXd guide;  // v of û(x, t) itself (the PINN control, before refinement)
  double guide_err = 0.0; // |guide − exact|
  RefineCurve naive, importance;
  double variance_ratio = 0.0, variance_ratio_cv = 0.0;  // sigma2 naive / sigma2 importance
  std::vector<FixedErrorPoint> fixed_error;              // paper's estimator
  std::vector<FixedErrorPoint> fixed_error_cv;           // control variate
};

// `guide` is û, `exact` the controller whose u*(x, t) the errors are measured
// against. `state_index` keys the Philox streams (one per state).
RefineResult refine_control(const systems::Sde& sde, const systems::FeatureMap& features,
                            const systems::FeatureCost& cost, const Controller& guide, const Controller& exact,
                            const Eigen::Ref<const Eigen::VectorXd>& x, double t, double T, double dt,
                            const RefineOptions& options, const RunContext& ctx, uint64_t state_index);

// The fixed-error comparison of two curves (exposed for tests).
std::vector<FixedErrorPoint> fixed_error_points(const std::vector<int64_t>& naive_n,
                                                const std::vector<double>& naive_rmse,
                                                const std::vector<int64_t>& is_n, const std::vector<double>& is_rmse);

}  // namespace pirl::control
