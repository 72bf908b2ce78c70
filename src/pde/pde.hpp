// The feature-space PDEs of the reduced model and their residuals.
//
// With the generator G_t = Σ_i α_iβ_i(ξ_i) ∂_i + ½ Σ_i α_i(ξ_i) ∂_ii:
//   value  (t ∈ [0, T], horizon T − t):  r φ − φ_t − G_t φ = 0,  φ(·, T) = exp(−r_T)
//   safety (t = outlook horizon):        F_t − G_t F = 0,         F(·, 0) = 1 on the safe set
// Coefficients come from the ReducedModel's Fit1D (constant / affine / table),
// evaluated once per collocation set because they do not depend on the network.
#pragma once
#include <string>

#include <torch/torch.h>

#include "models/field.hpp"
#include "pde/residual_scale.hpp"
#include "reduction/reduced_model.hpp"

namespace pirl::pde {

// f(x) elementwise, in torch ops: constant, affine, or the table's linear
// interpolation with linear extrapolation beyond its ends (as Fit1D does).
torch::Tensor fit_torch(const reduction::Fit1D& f, const torch::Tensor& x);

// ResidualScale: pde/residual_scale.hpp.

// Network-independent coefficients at a fixed set of points.
struct Coefficients {
  torch::Tensor alpha;  // (N×k) α_i(ξ_i)
  torch::Tensor drift;  // (N×k) α_iβ_i(ξ_i)
  torch::Tensor r;      // (N×1) running cost r(ξ) (value problems; zeros for safety)
};

class FeaturePde {
 public:
  explicit FeaturePde(reduction::ReducedModel model);

  reduction::ProblemKind kind() const { return model_.problem; }
  int k() const { return model_.k(); }
  const reduction::ReducedModel& model() const { return model_; }

  Coefficients coefficients(const torch::Tensor& xi) const;
  // Residual (N×1) from the field's jet at the same points as `c`.
  // j: a diagonal jet (u_t, u_xx), or the generator's jet (u_gen, jet()
  // below), which the fused jet evaluates with fewer streams.
  torch::Tensor residual(const models::FieldJet& j, const Coefficients& c, ResidualScale scale) const;
  // The field's jet for residual(), taken with the PDE's generator
  // L = time·∂_t + Σ αβ_i ∂_i + ½ Σ α_i ∂_i² at the points of `c`.
  models::FieldJet jet(models::PinnField& field, const torch::Tensor& xi, const torch::Tensor& t,
                       const models::JetFunction& fn, const Coefficients& c) const;
  // The generator's time coefficient: +1 for the value PDE (φ_t + Lφ = rφ),
  // −1 for the safety PDE (F_t = Σ αβ_i F_i + ½ Σ α_i F_ii).
  double time_coefficient() const;

 private:
  reduction::ReducedModel model_;
};

}  // namespace pirl::pde
