// Feature learning: the autoencoder-like network (models/autoencoder.hpp)
// trained on w_RC·L_RC + w_CT·L_CT, and the measures of what it learned.
//
//   L_RC = mean (g(p(x)) − c(x))²
//   L_CT = (1/k) Σ_i  [preimage]   mean over groups G of Var_G(a_i)/ā_i² + Var_G(a_ib_i)/mean((a_ib_i)²)
//                                  (variances about the group's linear trend in p_i)
//                     [tangential] mean |P⊥∇a_i|² ℓ²/ā_i² + mean |P⊥∇(a_ib_i)|² ℓ²/mean((a_ib_i)²)
// with a_i, a_ib_i from reduction/coefficients.hpp (the definitions `pirl
// reduce` uses), P⊥ = I − ĝĝᵀ the projection orthogonal to ĝ = ∇p_i/|∇p_i|,
// and ℓ the box's mean half-width. With w_cross > 0 both add
// w_cross · mean_{i<j} (∇p_iᵀσσᵀ∇p_j)²/(a_i a_j): the features must also be
// independent 1-D processes for the reduction to be exact (no cross-diffusion). Both terms are invariant to rescaling a
// feature, so the loss cannot be lowered by shrinking p_i; both are zero
// exactly when a_i and a_i b_i are constant on the level sets of p_i
// (Assumption 1).
//
// With w_split > 0 both also penalise, with that weight and in the same way
// as the drift, the variation of the drift's advection part ∇p_i · f alone
// (and so, with the drift's own term, of its curvature part ½Tr(σᵀ∇²p_iσ)).
// Assumption 1 needs only their sum constant on level sets; a network can
// meet that with a curvature that cancels the advection's variation inside
// the box (docs/feature-learning.md). Features h(w·x) of linear systems
// satisfy both parts separately, but not every valid feature of every
// system does, so this is a choice of the config, off by default.
//
// With w_unit > 0 both add w_unit · (1/k) Σ_i Var(a_i)/ā_i² over the batch:
// the diffusion of each feature must be constant, not only constant on level
// sets. This loses nothing: a feature that satisfies Assumption 1 has a
// constant-diffusion reparametrisation (the Lamperti transform
// ∫ dξ/√a_i(ξ)). It pins the parametrisation that the reconstruction leaves
// free: for linear analytic features it admits exactly their affine maps.
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <torch/torch.h>

#include "core/context.hpp"
#include "features/options.hpp"
#include "models/autoencoder.hpp"
#include "reduction/coefficients.hpp"
#include "systems/sde.hpp"

namespace pirl::features {

// Preimage groups of one batch: per feature, the threshold ε and the origin
// of the bins of width ε (refreshed every d batches, reused in between).
struct PreimageBins {
  std::vector<double> eps, origin;
  bool empty() const { return eps.empty(); }
};
// Recomputes the bins from the batch's feature values P (B×k).
PreimageBins preimage_bins(const at::Tensor& P, double eps_fraction);

// The optional terms of L_CT: cross-diffusion and unit diffusion (above).
struct CtTerms {
  double w_cross = 0.0;
  double w_unit = 0.0;
  double w_split = 0.0;  // weight of the advection part's own variation (below)
  // How the drift's (and the advection's) violation is made dimensionless:
  // false: over the batch's mean square of it; true: over its own variation
  // there, i.e. its variance (preimage) or mean |∇v|²ℓ² (tangential), so that
  // a large mean of the drift over the box does not shrink the loss
  // (FeaturesOptions::drift_norm).
  bool by_variation = false;
  CtTerms(double cross = 0.0, double unit = 0.0, double split = 0.0, bool variation = false)  // NOLINT
      : w_cross(cross), w_unit(unit), w_split(split), by_variation(variation) {}
};

// L_CT for features P = p(X) of states X (which require grad); sigma is σ as
// a dense n×m tensor of X's dtype; length = ℓ. Differentiable.
at::Tensor ct_loss_preimage(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                            const at::Tensor& P, const PreimageBins& bins, const CtTerms& terms = {});
at::Tensor ct_loss_tangential(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                              const at::Tensor& P, double length, const CtTerms& terms = {});

// What the tangential loss reads: the coefficients (a_i, a_ib_i, ∇p_i) and,
// per feature, the x-gradients (B×n) of a_i, of a_ib_i and, when asked for,
// of its advection part ∇p_i·f (undefined: constant, or not asked for).
struct TangentialTerms {
  reduction::FeatureCoefficients co;
  std::vector<at::Tensor> grad_a, grad_drift, grad_advection;
};
// By nested autograd through P = p(X) (X requires grad): any encoder.
TangentialTerms tangential_terms_autograd(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                                          const at::Tensor& P, bool advection);
// By the encoder's fused third-order jet (models/jet.hpp, mlp_jet3_fused):
// the same quantities, with ∇a_i = 2∇²p_i σσᵀ∇p_i and ∇(a_ib_i) = ∇²p_i f +
// J_fᵀ∇p_i + ∇(½σσᵀ : ∇²p_i); the advection's gradient always. P (when
// given) receives the features p(X), differentiable like encode(X).
TangentialTerms tangential_terms_jet(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                                     models::FeatureAutoencoder& model, at::Tensor* P = nullptr);
at::Tensor ct_loss_tangential(const TangentialTerms& t, const at::Tensor& sigma, double length,
                              const CtTerms& terms = {});

// Relative RMS residual (%) of the best affine least-squares map from the
// learned features L (N×k̂) to the reference features R (N×k), per reference
// feature (residual RMS / standard deviation of that feature), and their RMS
// over features. Invariant to any invertible affine map of L.
struct Representation {
  double pct = 0.0;
  std::vector<double> per_feature_pct;
  std::vector<double> mse;  // mean squared residual per reference feature (the paper's MSE(ξ, ξ̂))
};
Representation representation_error(const Eigen::MatrixXd& learned, const Eigen::MatrixXd& reference);

// 100 · ‖r̂ − c‖ / ‖c‖.
double reconstruction_error_pct(const Eigen::VectorXd& predicted, const Eigen::VectorXd& truth);

struct FeaturesData {
  Eigen::MatrixXd train, test;   // states, one per row
  Eigen::VectorXd c_train, c_test;
  Eigen::MatrixXd xi_test;       // reference features of the test states (for the metrics)
  // The polish's own states and costs (autoencoder.polish_sampling "sobol":
  // sobol_box_states); empty for "subset", whose states come from `train`.
  Eigen::MatrixXd polish;
  Eigen::VectorXd c_polish;
};

// `count` points of a scrambled Sobol sequence in the box [lower, upper] of
// `o` (n dimensions, n <= 21201), one per row: ATen's Sobol direction
// numbers, with a random linear matrix scramble and digital shift drawn from
// RandomStream(seed, streams::kSobolScramble) (the scheme of torch.quasirandom.SobolEngine,
// with pirl's generator), so the set depends on the seed alone.
Eigen::MatrixXd sobol_box_states(const FeaturesOptions& o, int n, int64_t count, uint64_t seed);

struct FeaturesTrainResult {
  models::FeatureAutoencoder model{nullptr};
  std::vector<std::array<double, 4>> history;  // step, loss, L_RC, L_CT
  double train_s = 0.0;      // Adam and polish, over every invocation of a resumed run
  double polish_s = 0.0;
  double adam_s = 0.0;         // this invocation's Adam seconds (its steps' rate)
  double adam_s_before = 0.0;  // earlier invocations' (the checkpoint's); -1: unknown, an older checkpoint
  double polish_before = 0.0;  // the loss over the polish states before the polish
  int64_t steps = 0;         // Adam steps
  int64_t polish_steps = 0;  // L-BFGS iterations after them (rows of history beyond `steps`)
  int64_t polish_restarts = 0;  // fresh L-BFGS starts after a stalled chunk (core/lbfgs.hpp)
  int64_t polish_states = 0; // the states they were run on
  // The decoder fits inside the polish (polish_decoder_every): the history
  // step each followed, and L_RC on the polish states before and after it.
  std::vector<std::array<double, 3>> polish_decoder_rc;
  int64_t resumed_from = -1;
};

struct FeaturesTrainControl {
  std::filesystem::path dir;   // checkpoint.pt goes here; empty: none
  bool resume = false;
  int64_t checkpoint_every = 100;
};

// Whether the tangential loss (the Adam phase's, or the polish's) runs on the
// fused third-order jet: autoencoder.derivatives "jet" or "auto" and an
// encoder it supports on a CPU device. "jet" with an unsupported encoder is an
// InputError; "auto" then falls back with a notice on `log` (when the
// tangential loss is used at all).
bool tangential_by_jet(const FeaturesOptions& o, int64_t n, c10::Device device, std::ostream* log);

// Trains the autoencoder on data.train (Algorithm 1): Adam, batches drawn by
// a seeded permutation per epoch, progress lines with losses, rate and ETA;
// then, with polish_steps > 0, L-BFGS on the same loss over a seeded subset.
FeaturesTrainResult train_features(const systems::Sde& sde, const FeaturesOptions& o, const FeaturesData& data,
                                   const RunContext& ctx, const FeaturesTrainControl& control = {});

// The decoder refit (FeaturesOptions::refit_steps): L_RC alone, the encoder
// frozen; Adam on minibatches of data.train by a seeded permutation per
// epoch, or L-BFGS on a seeded subset of refit_states of them (refit_optimizer).
struct RefitSummary {
  int64_t steps = 0;           // iterations run (L-BFGS: fewer once converged; all starts)
  int64_t lbfgs_restarts = 0;  // fresh L-BFGS starts after a stalled chunk (core/lbfgs.hpp), all starts
  std::vector<double> start_rc;  // L-BFGS: L_RC on the refit states at the end of each start
  int64_t start_kept = 1;        // 1-based: the start with the lowest of them
  double rc_before = 0.0, rc_after = 0.0;  // L_RC over the training states
  double train_s = 0.0;
};
RefitSummary refit_decoder(models::FeatureAutoencoder& model, const FeaturesOptions& o, const FeaturesData& data,
                           const RunContext& ctx);

// ξ̂ and r̂ of states X (rows), in float64.
Eigen::MatrixXd encode(models::FeatureAutoencoder& model, const Eigen::MatrixXd& X);
Eigen::VectorXd decode(models::FeatureAutoencoder& model, const Eigen::MatrixXd& XI);

}  // namespace pirl::features
