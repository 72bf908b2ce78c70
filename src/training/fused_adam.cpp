#include "training/fused_adam.hpp"

#include <cmath>
#include <string>

namespace pirl::training {
namespace {

// The update of torch::optim::Adam (LibTorch 1.13, amsgrad off), element by
// element in the same order and at the parameter's precision:
//   g  = grad + wd * p                      (when wd != 0)
//   m  = m * b1 + g * (1 - b1)               exp_avg.mul_(b1).add_(g, 1 - b1)
//   v  = v * b2 + (1 - b2) * (g * g)         exp_avg_sq.mul_(b2).addcmul_(g, g, 1 - b2)
//   den = sqrt(v) / sqrt(bc2) + eps          (exp_avg_sq.sqrt() / sqrt(bc2)).add_(eps)
//   p  = p + (-lr / bc1) * (m / den)         p.addcdiv_(m, den, -lr / bc1)
template <typename T>
void adam_update(T* p, const T* grad, T* m, T* v, int64_t n, double b1, double b2, double wd, double bc1,
                 double bc2, double eps, double lr) {
  const T tb1 = T(b1), tb2 = T(b2), one_m_b1 = T(1 - b1), one_m_b2 = T(1 - b2), twd = T(wd);
  const T sqrt_bc2 = T(std::sqrt(bc2)), teps = T(eps), step = T(-lr / bc1);
  const bool decay = wd != 0;
  for (int64_t i = 0; i < n; ++i) {
    T g = grad[i];
    if (decay) g = g + twd * p[i];
    const T mi = m[i] * tb1 + g * one_m_b1;
    const T vi = v[i] * tb2 + one_m_b2 * (g * g);
    m[i] = mi;
    v[i] = vi;
    const T den = std::sqrt(vi) / sqrt_bc2 + teps;
    p[i] = p[i] + step * (mi / den);
  }
}

bool fusable(const torch::Tensor& p, const torch::Tensor& g) {
  return p.device().is_cpu() && g.device().is_cpu() && !g.is_sparse() && p.is_contiguous() &&
         g.is_contiguous() && p.scalar_type() == g.scalar_type() &&
         (p.scalar_type() == torch::kFloat || p.scalar_type() == torch::kDouble);
}

}  // namespace

torch::Tensor FusedAdam::step(LossClosure closure) {
  torch::NoGradGuard no_grad;
  torch::Tensor loss;
  if (closure != nullptr) {
    at::AutoGradMode enable_grad(true);
    loss = closure();
  }
  // Fused only when every parameter qualifies and already has its state
  // (Adam's own first step creates it, under its own keys): one path per step,
  // so the moments and the step count stay Adam's either way.
  struct Update {
    torch::Tensor p;
    torch::optim::AdamParamState* state;
    const torch::optim::AdamOptions* options;
  };
  std::vector<Update> updates;
  bool fused = true;
  for (auto& group : param_groups()) {
    const auto& o = static_cast<const torch::optim::AdamOptions&>(group.options());
    fused = fused && !o.amsgrad();
    for (auto& p : group.params()) {
      if (!fused) break;
      if (!p.grad().defined()) continue;  // Adam leaves it alone too
      auto it = state_.find(c10::guts::to_string(p.unsafeGetTensorImpl()));
      auto* st = it == state_.end() ? nullptr : static_cast<torch::optim::AdamParamState*>(it->second.get());
      fused = st && fusable(p, p.grad()) && fusable(p, st->exp_avg()) && fusable(p, st->exp_avg_sq());
      if (fused) updates.push_back({p, st, &o});
    }
  }
  last_fused_ = fused;
  if (!fused) {
    torch::optim::Adam::step();  // the closure (if any) has run already
    return loss;
  }
  for (const Update& u : updates) {
    const double b1 = std::get<0>(u.options->betas()), b2 = std::get<1>(u.options->betas());
    u.state->step(u.state->step() + 1);
    const double bc1 = 1 - std::pow(b1, double(u.state->step())), bc2 = 1 - std::pow(b2, double(u.state->step()));
    const torch::Tensor& g = u.p.grad();
    AT_DISPATCH_FLOATING_TYPES(u.p.scalar_type(), "fused_adam", [&] {
      adam_update<scalar_t>(u.p.data_ptr<scalar_t>(), g.data_ptr<scalar_t>(), u.state->exp_avg().data_ptr<scalar_t>(),
                            u.state->exp_avg_sq().data_ptr<scalar_t>(), u.p.numel(), b1, b2, u.options->weight_decay(),
                            bc1, bc2, u.options->eps(), u.options->lr());
    });
  }
  return loss;
}

}  // namespace pirl::training
