#include "models/pinn.hpp"

#include <cmath>
#include <stdexcept>

namespace pirl::models {

PinnMlpImpl::PinnMlpImpl(const PinnOptions& options, c10::optional<at::Generator> generator) : options_(options) {
  TORCH_CHECK(options_.inputs >= 1, "PinnMlp: inputs must be >= 1");
  int64_t in = options_.inputs;
  std::vector<int64_t> widths = options_.hidden;
  TORCH_CHECK(options_.outputs >= 1, "PinnMlp: outputs must be >= 1");
  widths.push_back(options_.outputs);
  for (size_t l = 0; l < widths.size(); ++l) {
    TORCH_CHECK(widths[l] >= 1, "PinnMlp: layer width must be >= 1");
    auto lin = register_module("l" + std::to_string(l), torch::nn::Linear(in, widths[l]));
    torch::NoGradGuard g;
    double fan_in = double(in), fan_out = double(widths[l]);
    if (generator) {
      // torch::nn::Linear's own initialisation (kaiming_uniform_ of the
      // weight, then a uniform bias) draws from the global generator; the
      // same draws are taken from `generator`, so that the weights below are
      // those the global generator would give in its place.
      const double bound = 1.0 / std::sqrt(fan_in);
      lin->weight.uniform_(-bound, bound, generator);
      lin->bias.uniform_(-bound, bound, generator);
    }
    if (options_.init == Init::glorot_normal) {
      lin->weight.normal_(0.0, std::sqrt(2.0 / (fan_in + fan_out)), generator);
    } else {
      double a = std::sqrt(6.0 / (fan_in + fan_out));
      lin->weight.uniform_(-a, a, generator);
    }
    lin->bias.zero_();
    layers_.push_back(lin);
    in = widths[l];
  }
}

torch::Tensor PinnMlpImpl::activate(const torch::Tensor& x) const {
  switch (options_.activation) {
    case Activation::tanh: return torch::tanh(x);
    case Activation::sin: return torch::sin(x);
    case Activation::softplus: return torch::softplus(x);
    case Activation::gelu: return torch::gelu(x);
  }
  TORCH_CHECK(false, "PinnMlp: unknown activation ", int(options_.activation));
}

std::string activation_torchscript(Activation a) { return std::string("torch.") + enum_name(a); }

torch::Tensor PinnMlpImpl::hidden(const torch::Tensor& z) {
  torch::Tensor h = z;
  for (size_t l = 0; l + 1 < layers_.size(); ++l) h = activate(layers_[l]->forward(h));
  return h;
}

torch::Tensor PinnMlpImpl::forward(const torch::Tensor& z) { return layers_.back()->forward(hidden(z)); }

void check_jet_generator(const torch::Tensor& weights, const torch::Tensor& first_order, int64_t n, int64_t d,
                         int64_t q, const char* who) {
  if (weights.defined())
    TORCH_CHECK(weights.dim() == 2 && weights.size(0) == n && weights.size(1) == q, who,
                ": weights must be N x q = ", n, " x ", q, ", got ", weights.sizes());
  if (first_order.defined()) {
    TORCH_CHECK(weights.defined(), who, ": first-order coefficients need the second-order weights too");
    TORCH_CHECK(first_order.dim() == 2 && first_order.size(0) == n && first_order.size(1) == d, who,
                ": first-order coefficients must be N x d = ", n, " x ", d, ", got ", first_order.sizes());
  }
}

MlpJet mlp_jet_autograd(PinnMlp& net, const torch::Tensor& z_in, int64_t q, const torch::Tensor& weights,
                        const torch::Tensor& first_order) {
  check_jet_generator(weights, first_order, z_in.size(0), z_in.size(1), q, "mlp_jet_autograd");
  torch::Tensor z = z_in.detach().requires_grad_(true);
  MlpJet j;
  j.value = net->forward(z);
  j.grad = torch::autograd::grad({j.value.sum()}, {z}, {}, /*retain_graph=*/true, /*create_graph=*/true)[0];
  std::vector<torch::Tensor> cols;
  for (int64_t i = 0; i < q; ++i) {
    auto g2 = torch::autograd::grad({j.grad.select(1, i).sum()}, {z}, {}, true, true)[0];
    cols.push_back(g2.select(1, i));
  }
  j.hess_diag = q > 0 ? torch::stack(cols, 1) : torch::zeros({z.size(0), 0}, z.options());
  if (weights.defined()) {
    j.hess_weighted = (weights.detach().to(j.hess_diag.scalar_type()) * j.hess_diag).sum(1, true);
    j.hess_diag = torch::Tensor();
  }
  if (first_order.defined()) {
    j.generator = (first_order.detach().to(j.grad.scalar_type()) * j.grad).sum(1, true) + j.hess_weighted;
    j.grad = j.grad.narrow(1, 0, q);
    j.hess_weighted = torch::Tensor();
  }
  return j;
}

}  // namespace pirl::models
