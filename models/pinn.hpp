// The PINN: a plain MLP R^d -> R on normalised inputs z, plus the "jet"
// interface that returns its value and the input derivatives a PDE residual
// needs. Normalisation and output transforms are applied by the caller
// (pde/), composed with ordinary tensor ops, so that autograd sees them.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "models/choices.hpp"

namespace pirl::models {

struct PinnOptions {
  int64_t inputs = 3;                          // d = k features + time
  int64_t outputs = 1;                         // 1 for the PINN; k for a feature encoder
  std::vector<int64_t> hidden = {32, 32, 32};  // hidden widths (default: the paper's 3 x 32)
  Activation activation = Activation::tanh;
  Init init = Init::glorot_uniform;
};

class PinnMlpImpl : public torch::nn::Module {
 public:
  // The initial weights (options.init) come from `generator`, or from
  // torch's global generator when none is given.
  explicit PinnMlpImpl(const PinnOptions& options, c10::optional<at::Generator> generator = c10::nullopt);

  // z: (N×d) -> (N×1).
  torch::Tensor forward(const torch::Tensor& z);
  // The last hidden layer's activations (N×width), which the output layer
  // maps linearly: forward(z) = layers().back()(hidden(z)).
  torch::Tensor hidden(const torch::Tensor& z);
  torch::Tensor activate(const torch::Tensor& x) const;

  const PinnOptions& options() const { return options_; }
  // Linear layers in order: hidden layers, then the output layer.
  const std::vector<torch::nn::Linear>& layers() const { return layers_; }

 private:
  PinnOptions options_;
  std::vector<torch::nn::Linear> layers_;
};
TORCH_MODULE(PinnMlp);

// The TorchScript expression of an activation ("torch.tanh", ...), for
// exported modules.
std::string activation_torchscript(Activation activation);

// Value of the network and its input derivatives at z (N×d), in one of three
// modes:
//  - diagonal (no weights): value (N×1), grad (N×d) = ∂u/∂z_j, hess_diag
//    (N×q) = ∂²u/∂z_j² for j < q;
//  - weighted (per-point weights w, N×q): hess_weighted (N×1) =
//    Σ_{j<q} w_j ∂²u/∂z_j² instead of hess_diag (then undefined);
//  - generator (w and per-point first-order coefficients b, N×d): generator
//    (N×1) = Σ_{k<d} b_k ∂u/∂z_k + Σ_{j<q} w_j ∂²u/∂z_j², the whole linear
//    operator of a diagonal-generator PDE residual, and grad (N×q) only along
//    the q second-order inputs (the fused jet then needs no first-order stream
//    along the others, e.g. time); hess_* undefined.
// All outputs are differentiable with respect to the network parameters.
struct MlpJet {
  torch::Tensor value;
  torch::Tensor grad;
  torch::Tensor hess_diag;
  torch::Tensor hess_weighted;
  torch::Tensor generator;
};

// Reference implementation: nested torch::autograd::grad with create_graph
// (the weighted sum and the generator are formed from the full gradient and
// the diagonal; w and b get no gradient).
MlpJet mlp_jet_autograd(PinnMlp& net, const torch::Tensor& z, int64_t second_order_inputs,
                        const torch::Tensor& weights = {}, const torch::Tensor& first_order = {});

// Checks a jet's weights (N×q) and first-order coefficients (N×d, only with
// weights) against N points, d inputs and q second-order inputs (either
// path's contract); `who` names the caller in the message.
void check_jet_generator(const torch::Tensor& weights, const torch::Tensor& first_order, int64_t n, int64_t d,
                         int64_t q, const char* who);

}  // namespace pirl::models
