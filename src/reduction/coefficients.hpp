// The comparison theorem's per-state coefficients of features p: R^n -> R^k,
// by LibTorch autograd (paper, "Comparison Theorem for Feature Identification"):
//   a_i(x)       = ∇p_iᵀ σσᵀ ∇p_i                      (diffusion of ξ_i)
//   a_i(x)b_i(x) = ∇p_i · f(x) + ½ Tr(σᵀ ∇²p_i σ)       (drift of ξ_i, the generator A^U p_i)
// One definition serves `pirl reduce` (on level sets of given features) and
// the feature autoencoder's comparison-theorem loss (models/ and features/),
// which differentiates through it again (create_graph).
#pragma once
#include <vector>

#include <torch/torch.h>

#include "systems/sde.hpp"

namespace pirl::reduction {

struct FeatureCoefficients {
  std::vector<at::Tensor> grad;  // ∇p_i (B×n), one per feature
  std::vector<at::Tensor> sgrad; // σ(x)ᵀ∇p_i (B×m), detached, one per feature
  at::Tensor a;                  // (B×k); only column `only` is filled when only ≥ 0 (others 0)
  at::Tensor drift;              // (B×k), a_i b_i; likewise
  at::Tensor advection;          // (B×k), the part ∇p_i · f of the drift (the rest is ½ Tr(σᵀ∇²p_iσ)); likewise
};

// X: (B×n) states that require grad; P = p(X) (B×k), computed from X.
// sigma: σ as a dense (n×m) tensor of X's dtype (ignored, and may be
// undefined, for a state-dependent σ(x), which is evaluated at X). For
// n > 64 with σσᵀ diagonal, the Hessian term takes two Hessian-vector
// products per state when ∇²p_i is diagonal (certified per batch; radial and
// block squared norms), else one per column of σ. With create_graph the
// results stay differentiable (for losses on them); without it only the
// first derivatives keep a graph, as the Hessian-vector products need.
// only ≥ 0: a and drift of that feature alone (the gradients of all).
FeatureCoefficients feature_coefficients(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                                         const at::Tensor& P, bool create_graph, int only = -1);

}  // namespace pirl::reduction
