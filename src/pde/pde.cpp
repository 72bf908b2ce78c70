#include "pde/pde.hpp"

#include <stdexcept>

namespace pirl::pde {

torch::Tensor fit_torch(const reduction::Fit1D& f, const torch::Tensor& x) {
  using K = reduction::Fit1D::Kind;
  switch (f.kind) {
    case K::constant: return torch::full_like(x, f.value);
    case K::affine: return x * f.slope + f.intercept;
    case K::table: {
      TORCH_CHECK(!f.grid.empty() && f.grid.size() == f.values.size(), "fit_torch: malformed table");
      if (f.grid.size() == 1) return torch::full_like(x, f.values[0]);
      auto opts = x.options();
      auto g = torch::tensor(f.grid, torch::kFloat64).to(opts);
      auto v = torch::tensor(f.values, torch::kFloat64).to(opts);
      const int64_t n = g.size(0);
      auto flat = x.reshape({-1}).contiguous();
      // Segment i with g_i <= x < g_{i+1}, clamped to the end segments so that
      // points outside the table extrapolate linearly.
      auto idx = (torch::searchsorted(g, flat, /*out_int32=*/false, /*right=*/true) - 1).clamp(0, n - 2);
      auto g0 = g.index_select(0, idx), g1 = g.index_select(0, idx + 1);
      auto v0 = v.index_select(0, idx), v1 = v.index_select(0, idx + 1);
      auto out = v0 + (flat - g0) / (g1 - g0) * (v1 - v0);
      return out.reshape(x.sizes());
    }
    case K::chebyshev: {
      // Per point (coefficients are fixed, evaluated once per point set).
      auto flat = x.detach().to(torch::kCPU, torch::kFloat64).reshape({-1}).contiguous();
      auto out = torch::empty_like(flat);
      const double* in = flat.data_ptr<double>();
      double* o = out.data_ptr<double>();
      for (int64_t i = 0; i < flat.numel(); ++i) o[i] = f(in[i]);
      return out.reshape(x.sizes()).to(x.options());
    }
  }
  return {};
}

FeaturePde::FeaturePde(reduction::ReducedModel model) : model_(std::move(model)) {
  TORCH_CHECK(model_.k() >= 1, "FeaturePde: the reduced model has no features");
}

Coefficients FeaturePde::coefficients(const torch::Tensor& xi) const {
  torch::NoGradGuard no_grad;
  TORCH_CHECK(xi.dim() == 2 && xi.size(1) == k(), "FeaturePde: xi must be N x k");
  std::vector<torch::Tensor> a, d;
  for (int i = 0; i < k(); ++i) {
    auto col = xi.select(1, i);
    a.push_back(fit_torch(model_.features[size_t(i)].alpha, col));
    d.push_back(fit_torch(model_.features[size_t(i)].drift, col));
  }
  Coefficients c;
  c.alpha = torch::stack(a, 1);
  c.drift = torch::stack(d, 1);
  if (model_.problem == reduction::ProblemKind::value)
    c.r = model_.cost.running_torch(xi).to(xi.options()).reshape({-1, 1});
  else
    c.r = torch::zeros({xi.size(0), 1}, xi.options());
  return c;
}

double FeaturePde::time_coefficient() const {
  return model_.problem == reduction::ProblemKind::safety ? -1.0 : 1.0;
}

torch::Tensor FeaturePde::residual(const models::FieldJet& j, const Coefficients& c, ResidualScale scale) const {
  // L u = time·u_t + Σ αβ_i u_i + ½ Σ α_i u_ii (and L g): as the generator's
  // jet carries it (jet() below), or formed from a diagonal jet.
  const double time = time_coefficient();
  auto generator = [&](const torch::Tensor& f_t, const torch::Tensor& f_x, const torch::Tensor& f_xx) {
    return time * f_t + (c.drift * f_x).sum(1, true) + 0.5 * (c.alpha * f_xx).sum(1, true);
  };
  const bool diagonal = !j.u_gen.defined();
  auto u_gen = [&] { return diagonal ? generator(j.u_t, j.u_x, j.u_xx) : j.u_gen; };
  if (model_.problem == reduction::ProblemKind::safety) return -u_gen();  // F_t − Σ αβ_i F_i − ½ Σ α_i F_ii
  if (scale == ResidualScale::log) {
    if (j.g.defined()) {
      const torch::Tensor g_gen = diagonal ? generator(j.g_t, j.g_x, j.g_xx) : j.g_gen;
      return c.r + g_gen - 0.5 * (c.alpha * j.g_x * j.g_x).sum(1, true);
    }
    return (c.r * j.u - u_gen()) / j.u;
  }
  return c.r * j.u - u_gen();
}

models::FieldJet FeaturePde::jet(models::PinnField& field, const torch::Tensor& xi, const torch::Tensor& t,
                                 const models::JetFunction& fn, const Coefficients& c) const {
  return field->jet(xi, t, fn, models::FieldGenerator{c.drift, c.alpha, time_coefficient()});
}

}  // namespace pirl::pde
