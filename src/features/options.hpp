// Options of feature learning (`autoencoder` section of a config): the
// autoencoder-like network, its loss w_RC·L_RC + w_CT·L_CT, the training
// states and the schedule (paper, appendix "Representation Learning with
// Autoencoder-like Neural Networks", Algorithm 1).
#pragma once
#include <array>
#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/choices.hpp"
#include "core/enum_names.hpp"
#include "models/choices.hpp"

namespace pirl::features {

// The comparison-theorem loss (FeaturesOptions::loss).
enum class FeatureLoss { preimage, tangential, none };
constexpr std::array<EnumName<FeatureLoss>, 3> enum_names(FeatureLoss) {
  return {{{FeatureLoss::preimage, "preimage"}, {FeatureLoss::tangential, "tangential"}, {FeatureLoss::none, "none"}}};
}

// Normaliser of the drift terms of L_CT (FeaturesOptions::drift_norm).
enum class DriftNorm { mean_square, variation };
constexpr std::array<EnumName<DriftNorm>, 2> enum_names(DriftNorm) {
  return {{{DriftNorm::mean_square, "mean_square"}, {DriftNorm::variation, "variation"}}};
}

// Which states the polish runs on (FeaturesOptions::polish_sampling).
enum class PolishSampling { subset, sobol };
constexpr std::array<EnumName<PolishSampling>, 2> enum_names(PolishSampling) {
  return {{{PolishSampling::subset, "subset"}, {PolishSampling::sobol, "sobol"}}};
}

// The decoder refit's optimiser (FeaturesOptions::refit_optimizer).
enum class RefitOptimizer { adam, lbfgs, varpro };
constexpr std::array<EnumName<RefitOptimizer>, 3> enum_names(RefitOptimizer) {
  return {{{RefitOptimizer::adam, "adam"}, {RefitOptimizer::lbfgs, "lbfgs"}, {RefitOptimizer::varpro, "varpro"}}};
}

struct FeaturesOptions {
  int64_t k = 2;                               // features to learn
  std::vector<int64_t> encoder = {100, 10};    // hidden widths of p_θ (paper's feature-learning run)
  std::vector<int64_t> decoder = {10, 100};    // hidden widths of g_θ
  Activation activation = Activation::tanh;
  // Comparison-theorem loss: "preimage" (paper: group states by feature value
  // with threshold ε, penalise the variation of a_i and a_i b_i in each
  // group), "tangential" (penalise the parts of ∇a_i and ∇(a_i b_i)
  // orthogonal to ∇p_i; no preimage search) or "none".
  FeatureLoss loss = FeatureLoss::preimage;
  double w_rc = 10.0;  // appendix: w_RC = 10, w_CT = 1 for the 3-d test case
  double w_ct = 1.0;
  // Fraction of the steps over which w_CT ramps up linearly from 0: the
  // reconstruction first finds the cost's subspace, then the
  // comparison-theorem loss straightens the features within it.
  double ct_warmup = 0.0;
  // Weight (inside L_CT) of the cross-diffusion penalty between features: the
  // reduction to independent 1-D processes needs ∇p_iᵀσσᵀ∇p_j = 0. Without it
  // the features may collapse onto one direction.
  double w_cross = 1.0;
  // Weight (inside L_CT) of the unit-diffusion term Var(a_i)/ā_i²
  // (features/learn.hpp): picks the constant-diffusion parametrisation of
  // each feature. 0 leaves the parametrisation to the reconstruction.
  double w_unit = 0.0;
  // Weight (inside L_CT) of the variation of the drift's advection part
  // alone (features/learn.hpp); 0: only the drift as a whole.
  double w_split = 0.0;
  // Normaliser of the drift terms of L_CT: "mean_square" divides a drift's
  // violation by its mean square over the batch; "variation" by its own
  // variation (variance for the preimage loss, mean |∇v|²ℓ² for the
  // tangential one). On a box away from the origin the drift's mean dominates
  // its mean square and shrinks every violation by the same large factor.
  DriftNorm drift_norm = DriftNorm::mean_square;
  // Training states: the box [lower, upper] (n entries each, or one for all),
  // as a grid of spacing grid_step (> 0; paper: 0.01) or `samples` uniform draws.
  std::vector<double> lower, upper;
  double grid_step = 0.0;
  int64_t samples = 20000;
  double held_out = 0.2;        // fraction of the states kept out of training, for the metrics
  int64_t eval_states = 20000;  // at most this many held-out states are evaluated
  // Schedule (paper: 5 epochs of 100 iterations, batch 1000, Adam lr 1e-3).
  int64_t epochs = 5;
  int64_t iterations = 100;  // batches per epoch
  int64_t batch = 1000;
  double lr = 1e-3;
  double lr_final = 1e-3;    // geometric decay from lr to lr_final over the run
  int64_t refresh = 1;       // d: preimage groups are recomputed every d batches
  double eps_fraction = 0.2; // ε = eps_fraction × mean |ξ_{b+1} − ξ_b| over the batch (appendix: 1/5)
  FloatType dtype = FloatType::float32;
  // Derivatives of the tangential loss (Adam phase or polish): "jet" (the
  // encoder's fused third-order jet, models/jet.hpp; CPU, tanh/sin/softplus,
  // n <= 8), "autograd" (nested autograd, any encoder) or "auto" (the jet
  // where it applies).
  models::Derivatives derivatives = models::Derivatives::automatic;
  // Independent trainings, restart i with seed + i - 1 (the first is the
  // run's seed itself). The one kept has the smallest Assumption-1
  // spread on held-out states (the reduce machinery's check, which needs no
  // analytic features); the others are reported. Different initialisations
  // end in different minima of L_AE, and the loss does not rank them by how
  // exact the reduction is.
  int64_t restarts = 1;
  // Assumption-1 check of the learned features by the reduce machinery.
  int64_t reduce_levels = 9;   // level sets per feature, at quantiles of ξ̂ on held-out states
  double reduce_scale = 0.25;  // sampling spread on a level set, as a fraction of the box half-width
  // Polish: after the Adam steps, this many L-BFGS iterations (strong Wolfe)
  // on the whole loss, encoder and decoder, over one seeded subset of
  // polish_states training states. 0: off.
  int64_t polish_steps = 0;
  int64_t polish_states = 5000;
  // Which states the polish runs on. "subset": a seeded random subset of the
  // training states. "sobol": polish_states points of a scrambled Sobol
  // sequence in the box (seeded; neither training nor held-out states). The
  // polish fits its few thousand states closely, so a random subset's
  // sampling noise is what it then fits; a Sobol set's error in the mean of a
  // smooth function is far smaller (docs/feature-learning-studies.md).
  PolishSampling polish_sampling = PolishSampling::subset;
  // w_RC of the polish (> 0; unset: w_rc). The Adam phase needs the
  // reconstruction to find the cost's features; at the end of it the loss's
  // minimum trades a small violation of Assumption 1 (a warp, a mixture of
  // features) for the decoder's residual, in proportion to w_RC/w_CT.
  double polish_w_rc = 0.0;
  // dtype of the polish ("float32" or "float64"; unset: dtype). In float32
  // the polish stalls where the loss reaches its rounding floor (L-BFGS finds
  // no decrease along any line); a float32 run can polish in float64, the
  // model returning to float32 afterwards.
  std::optional<FloatType> polish_dtype;
  // Every this many polish iterations (at the first 20-iteration chunk end
  // at or past each multiple, and so also at the polish's end when it is
  // one), the decoder alone is fitted to the polish states' cost for
  // polish_decoder_steps L-BFGS iterations, the encoder held fixed, and the
  // polish's L-BFGS starts afresh. Joint L-BFGS leaves the decoder's misfit
  // well above what the features allow, and L_RC's gradient pulls the
  // encoder by that misfit. 0: off.
  // Each fit has polish_decoder_starts starts, jittered as the refit's
  // (refit_jitter), and keeps the best: the fit is non-convex, and from the
  // decoder as it is it may not move at all.
  int64_t polish_decoder_every = 0;
  int64_t polish_decoder_steps = 200;
  int64_t polish_decoder_starts = 1;
  // Variable projection inside the polish: every loss evaluation solves the
  // decoder's output layer by ridge least squares (OutputProjection, as the
  // "varpro" refit, but by QR), and L-BFGS moves the encoder and the
  // decoder's hidden layers only. L_RC then falls by orders of magnitude, so
  // polish_w_rc must rise as much to keep its share of the loss. No decoder
  // fits.
  bool polish_project = false;
  // Decoder refit: after training, the encoder is frozen and the decoder alone
  // is fitted to c(x) for this many Adam steps (lr decaying geometrically
  // from refit_lr to refit_lr / 100). The features, and so every
  // Assumption-1 measure, are unchanged; the reconstruction is no longer
  // traded against L_CT. 0: off.
  int64_t refit_steps = 0;
  double refit_lr = 1e-3;
  // "adam": minibatches of the training states, lr decaying as above;
  // "lbfgs": L-BFGS (strong Wolfe line search) on one seeded subset of
  // refit_states training states, refit_steps iterations. The decoder's
  // input is only k-dimensional, so the full-batch fit converges to the
  // features' information limit where Adam's noise floor stops short.
  RefitOptimizer refit_optimizer = RefitOptimizer::adam;
  bool refit_by_lbfgs() const { return refit_optimizer != RefitOptimizer::adam; }  // lbfgs or varpro
  int64_t refit_states = 20000;
  // L-BFGS refit: starts of the fit, the first from the trained decoder, the
  // others from it with each parameter tensor jittered by refit_jitter times
  // its RMS; the start with the lowest L_RC on the refit states is kept (the
  // fit is non-convex: the same decoder and states can end in different
  // minima).
  int64_t refit_starts = 1;
  double refit_jitter = 0.1;
  // Closing the loop: after learning, run the whole pipeline (`pirl run`) on
  // the learned features with the decoder as the cost, and on the config's
  // analytic features, and compare both at states of the box (app/cmd_features.cpp).
  bool pipeline = false;
};

inline double polish_w_rc(const FeaturesOptions& o) { return o.polish_w_rc > 0 ? o.polish_w_rc : o.w_rc; }
inline FloatType polish_dtype(const FeaturesOptions& o) { return o.polish_dtype.value_or(o.dtype); }

// Grid points along coordinate j of the box (grid_step > 0), and their
// product over all coordinates (a double: it may exceed any integer type).
inline int64_t grid_axis_count(const FeaturesOptions& o, size_t j) {
  return int64_t(std::floor((o.upper[j] - o.lower[j]) / o.grid_step + 1e-9)) + 1;
}
inline double grid_state_count(const FeaturesOptions& o) {
  double states = 1.0;
  for (size_t j = 0; j < o.lower.size(); ++j) states *= double(grid_axis_count(o, j));
  return states;
}

}  // namespace pirl::features
