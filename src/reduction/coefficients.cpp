#include "reduction/coefficients.hpp"

#include <ATen/CPUGeneratorImpl.h>

namespace pirl::reduction {

namespace {

// σ at the batch, in one of three forms (σ(x) is evaluated at X without a
// graph: the generator's coefficients are Tr(σσᵀ∇²p) and ∇pᵀσσᵀ∇p at x, and
// σ's own derivatives never enter them).
struct SigmaBatch {
  // constant_diagonal: a constant scalar or diagonal σ kept as its diagonal
  // (n), never as the dense n×n matrix (800 MB at n = 10,000).
  enum class Form { constant, constant_diagonal, diagonal, dense } form = Form::constant;
  at::Tensor S;  // constant: (n×m); constant_diagonal: (n); diagonal: (B×n) per state; dense: (B×n×m)
  int64_t m = 0;
};

SigmaBatch sigma_batch(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X) {
  SigmaBatch sb;
  if (!sde.sigma().state_dependent()) {
    if (!sigma.defined()) {  // scalar or diagonal σ of a large system (see reduce.cpp)
      const Eigen::VectorXd& d = sde.sigma().diagonal();
      sb.form = SigmaBatch::Form::constant_diagonal;
      sb.S = torch::tensor(std::vector<double>(d.data(), d.data() + d.size()), torch::kFloat64).to(X.options());
      sb.m = sb.S.size(0);
      return sb;
    }
    sb.S = sigma;
    sb.m = sigma.size(1);
    return sb;
  }
  torch::NoGradGuard ng;
  sb.S = sde.sigma().at(X.detach());
  if (sde.sigma().diagonal_form()) {
    sb.form = SigmaBatch::Form::diagonal;
    sb.m = sb.S.size(1);
  } else {
    sb.form = SigmaBatch::Form::dense;
    sb.m = sb.S.size(2);
  }
  return sb;
}

// σᵀv per state (B×m).
at::Tensor sigma_t(const SigmaBatch& sb, const at::Tensor& V) {
  switch (sb.form) {
    case SigmaBatch::Form::constant: return torch::mm(V, sb.S);
    case SigmaBatch::Form::constant_diagonal: return V * sb.S.unsqueeze(0);
    case SigmaBatch::Form::diagonal: return V * sb.S;
    case SigmaBatch::Form::dense: return torch::bmm(V.unsqueeze(1), sb.S).squeeze(1);
  }
  return {};
}

// Column c of σ per state (B×n).
at::Tensor sigma_col(const SigmaBatch& sb, int64_t c, int64_t B) {
  if (sb.form == SigmaBatch::Form::constant) return sb.S.select(1, c).unsqueeze(0).expand({B, -1});
  if (sb.form == SigmaBatch::Form::constant_diagonal) {
    at::Tensor col = torch::zeros({B, sb.S.size(0)}, sb.S.options());
    col.select(1, c).fill_(sb.S[c]);
    return col;
  }
  if (sb.form == SigmaBatch::Form::diagonal) {
    at::Tensor col = torch::zeros_like(sb.S);
    col.select(1, c).copy_(sb.S.select(1, c));
    return col;
  }
  return sb.S.select(2, c);
}

// diag(σσᵀ) per state (B×n), for a σ whose σσᵀ is diagonal; undefined otherwise.
at::Tensor diagonal_sigma2(const systems::Sde& sde, const SigmaBatch& sb, int64_t B) {
  if (sb.form == SigmaBatch::Form::diagonal) return sb.S.pow(2);
  if (sb.form == SigmaBatch::Form::constant_diagonal) return sb.S.pow(2).unsqueeze(0).expand({B, -1});
  if (sb.form == SigmaBatch::Form::constant && sde.sigma().kind() != systems::DiffusionSpec::Kind::dense)
    return sb.S.diagonal().pow(2).unsqueeze(0).expand({B, -1});
  return {};
}

}  // namespace

FeatureCoefficients feature_coefficients(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                                         const at::Tensor& P, bool create_graph, int only) {
  torch::AutoGradMode on(true);
  const int64_t B = X.size(0), n = X.size(1), k = P.size(1);
  const SigmaBatch sb = sigma_batch(sde, sigma, X);
  const int64_t m = sb.m;
  // A diagonal σσᵀ over many states: try the diagonal-Hessian probe first
  // (two Hessian-vector products per state instead of m; see below).
  const at::Tensor d2 = n > 64 ? diagonal_sigma2(sde, sb, B) : at::Tensor();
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
      out.sgrad.push_back(sigma_t(sb, G).detach());
      a_cols.push_back(zero);
      d_cols.push_back(zero);
      v_cols.push_back(zero);
      continue;
    }
    at::Tensor Gs = sigma_t(sb, G);  // (B×m) = σᵀ∇p_i per state
    out.sgrad.push_back(Gs.detach());
    at::Tensor a = Gs.pow(2).sum(1);
    at::Tensor drift = (G * f).sum(1);
    at::Tensor advection = drift;
    if (G.requires_grad()) {
      at::Tensor tr;
      if (d2.defined()) {
        // ½ Tr(σσᵀH) = ½ Σ_j d_j H_jj when σσᵀ = diag(d). If H is diagonal,
        // H·1 is its diagonal and H·g = (H·1) ⊙ g for any g; with g Gaussian
        // the second identity fails almost surely when H has an off-diagonal
        // entry in a row, so it certifies the shortcut (to rounding).
        at::Tensor h1 = torch::autograd::grad({G.sum()}, {X}, {}, true, create_graph, true)[0];
        at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(0x9e3779b97f4a7c15ULL);
        at::Tensor g = torch::randn({B, n}, gen, torch::TensorOptions().dtype(X.dtype())).to(X.device());
        at::Tensor hg = torch::autograd::grad({(G * g).sum()}, {X}, {}, true, false, true)[0];
        if (!h1.defined()) h1 = torch::zeros_like(X);
        if (!hg.defined()) hg = torch::zeros_like(X);
        const double scale = (h1.detach().abs() * g.abs()).max().item<double>() + 1e-300;
        if ((hg - h1.detach() * g).abs().max().item<double>() <= 1e-10 * scale) tr = (h1 * d2).sum(1);
      }
      if (!tr.defined()) {
        // ½ Tr(σᵀ H σ) = ½ Σ_c σ_cᵀ H σ_c, with H σ_c = ∇(∇p_i · σ_c).
        tr = zero;
        if (sb.form == SigmaBatch::Form::constant) {  // σ_c constant: one product per column
          for (int64_t c = 0; c < m; ++c) {
            at::Tensor hv = torch::autograd::grad({Gs.select(1, c).sum()}, {X}, {}, /*retain_graph=*/true,
                                                  create_graph, /*allow_unused=*/true)[0];
            if (hv.defined()) tr = tr + torch::mv(hv, sb.S.select(1, c));
          }
        }
        for (int64_t c = 0; c < m && sb.form != SigmaBatch::Form::constant; ++c) {
          const at::Tensor col = sigma_col(sb, c, B);
          at::Tensor hv = torch::autograd::grad({(G * col).sum()}, {X}, {}, /*retain_graph=*/true, create_graph,
                                                /*allow_unused=*/true)[0];
          if (hv.defined()) tr = tr + (hv * col).sum(1);
        }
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
