#include "reduction/coefficients.hpp"

namespace pirl::reduction {

FeatureCoefficients feature_coefficients(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                                         const at::Tensor& P, bool create_graph, int only) {
  torch::AutoGradMode on(true);
  const int64_t B = X.size(0), k = P.size(1), m = sigma.size(1);
  FeatureCoefficients out;
  std::vector<at::Tensor> a_cols, d_cols, v_cols;
  const at::Tensor zero = torch::zeros({B}, X.options());
  const at::Tensor f = sde.drift_torch(X);  // (B×n)
  for (int64_t i = 0; i < k; ++i) {
    // Every ∇p_i keeps its graph: the Hessian-vector products below (and a
    // caller's loss) differentiate it again.
    at::Tensor G = torch::autograd::grad({P.select(1, i).sum()}, {X}, {}, /*retain_graph=*/true,
                                         /*create_graph=*/true, /*allow_unused=*/true)[0];
    if (!G.defined()) G = torch::zeros_like(X);
    out.grad.push_back(G);
    if (only >= 0 && i != only) {
      a_cols.push_back(zero);
      d_cols.push_back(zero);
      v_cols.push_back(zero);
      continue;
    }
    at::Tensor Gs = torch::mm(G, sigma);  // (B×m) = σᵀ∇p_i per state
    at::Tensor a = Gs.pow(2).sum(1);
    at::Tensor drift = (G * f).sum(1);
    at::Tensor advection = drift;
    // ½ Tr(σᵀ H σ) = ½ Σ_c σ_cᵀ H σ_c, with H σ_c = ∇(∇p_i · σ_c).
    if (G.requires_grad()) {
      at::Tensor tr = zero;
      for (int64_t c = 0; c < m; ++c) {
        at::Tensor hv = torch::autograd::grad({Gs.select(1, c).sum()}, {X}, {}, /*retain_graph=*/true,
                                              create_graph, /*allow_unused=*/true)[0];
        if (hv.defined()) tr = tr + torch::mv(hv, sigma.select(1, c));
      }
      drift = drift + 0.5 * tr;
    }
    if (!create_graph) {
      a = a.detach();
      drift = drift.detach();
      advection = advection.detach();
    }
    a_cols.push_back(a);
    d_cols.push_back(drift);
    v_cols.push_back(advection);
  }
  out.a = torch::stack(a_cols, 1);
  out.drift = torch::stack(d_cols, 1);
  out.advection = torch::stack(v_cols, 1);
  return out;
}

}  // namespace pirl::reduction
