// The PINN as a field u(ξ, t): input normalisation, the MLP, and an output
// transform that builds the terminal (value) or initial (safety) condition in
// exactly. Also its derivative jet (u, u_t, ∇_ξ u, diag ∇²_ξ u), composed by
// the chain rule from the MLP's jet in normalised inputs, and TorchScript
// export of the whole map (ξ, t) -> u.
#pragma once
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <memory>
#include <string>
#include <vector>

#include <torch/script.h>
#include <torch/torch.h>

#include "models/pinn.hpp"

namespace pirl::models {

// Terminal cost r_T(ξ) baked into the value transform.
struct TerminalCost {
  // module: r_T = terminal_cost(xi) of a user's scripted problem module
  // (systems/user_module.hpp), differentiated by autograd and embedded in
  // the export as its submodule `problem`.
  enum class Kind { none, quadratic, min_affine, mlp, module };
  Kind kind = Kind::none;
  std::vector<double> weights;           // quadratic: r_T = Σ_i w_i ξ_i²
  std::vector<std::vector<double>> C;    // min_affine: r_T = min_j (C_j · ξ + d_j)
  std::vector<double> d;
  // mlp: r_T = g(clamp(ξ, lower, upper)), a learned decoder (systems/cost.hpp):
  // layer l maps h to act(h W_lᵀ + b_l), the last without act; W_l is (out×in).
  std::vector<torch::Tensor> mlp_weights, mlp_biases;
  Activation mlp_activation = Activation::tanh;
  std::vector<double> mlp_lower, mlp_upper;  // clamping box, k entries each
  std::shared_ptr<torch::jit::Module> module;  // module kind
};

// OutputTransform: models/choices.hpp.

struct FieldOptions {
  int k = 2;                     // number of features; the MLP has k + 1 inputs
  PinnOptions net;               // `inputs` is overwritten with k + 1
  // Box of (ξ_1..ξ_k, t) mapped affinely onto [−1, 1]^{k+1}; empty = no normalisation.
  std::vector<double> lower, upper;
  OutputTransform output = OutputTransform::identity;
  double T = 1.0;                // value_exp: final time
  TerminalCost terminal;         // value_exp: r_T
  // Weights are drawn from the counter-based Philox stream (seed, layer), so
  // the initial network depends on the seed alone, not on torch's global RNG.
  uint64_t seed = 0;
};

// A diagonal generator with per-point coefficients,
//   L = time·∂_t + Σ_i drift_i ∂/∂ξ_i + ½ Σ_i alpha_i ∂²/∂ξ_i²,
// drift and alpha (N×k) at the jet's points; time is +1 or −1 (the value
// PDE's φ_t + Lφ, the safety PDE's F_t − ...).
struct FieldGenerator {
  torch::Tensor drift, alpha;
  double time = 1.0;
};

// Values and input derivatives of the field at N points; all differentiable
// with respect to the parameters. For value_exp, g* holds the same jet of
// g = −log φ (undefined otherwise), which a log-scaled residual uses directly.
// A jet taken with a generator L has u, u_x and u_gen = L u (and g, g_x,
// g_gen = L g), and no u_t or u_xx: the fused jet then carries L as one
// stream, with no first-order stream along t.
struct FieldJet {
  torch::Tensor u, u_t, u_x, u_xx;  // (N×1), (N×1), (N×k), (N×k)
  torch::Tensor g, g_t, g_x, g_xx;
  torch::Tensor u_gen, g_gen;       // (N×1)
};

// The MLP's derivative jet: mlp_jet_autograd, or the fused jet (models/jet.hpp)
// when it is part of the build.
// Arguments: the network, z, q, the per-point weights and first-order
// coefficients (undefined: the diagonal; see MlpJet).
using JetFunction =
    std::function<MlpJet(PinnMlp&, const torch::Tensor&, int64_t, const torch::Tensor&, const torch::Tensor&)>;
// `derivatives` is train.derivatives (automatic: the jet where it supports
// `net`, else autograd). Throws pirl::InputError naming train.derivatives
// for an unsupported choice.
JetFunction jet_function(Derivatives derivatives, const PinnOptions& net, int64_t q, std::ostream* log,
                         c10::Device device = c10::kCPU);
bool fused_jet_available();

class PinnFieldImpl : public torch::nn::Module {
 public:
  explicit PinnFieldImpl(FieldOptions options);

  // xi (N×k), t (N×1) -> u (N×1).
  torch::Tensor forward(const torch::Tensor& xi, const torch::Tensor& t);
  // −log φ for value_exp (N×1); throws otherwise.
  torch::Tensor neg_log(const torch::Tensor& xi, const torch::Tensor& t);
  // The diagonal jet: u, u_t, u_x, u_xx (and g*).
  FieldJet jet(const torch::Tensor& xi, const torch::Tensor& t, const JetFunction& fn = mlp_jet_autograd);
  // The generator's jet: u, u_x, u_gen = L u (and g, g_x, g_gen).
  FieldJet jet(const torch::Tensor& xi, const torch::Tensor& t, const JetFunction& fn, const FieldGenerator& L);

  const FieldOptions& options() const { return options_; }
  PinnMlp& net() { return net_; }
  torch::Tensor normalise(const torch::Tensor& xi, const torch::Tensor& t) const;

 private:
  // r_T and its gradient / diagonal Hessian at xi (no parameters involved).
  void terminal_jet(const torch::Tensor& xi, torch::Tensor& r, torch::Tensor& r_x, torch::Tensor& r_xx) const;

  FieldOptions options_;
  PinnMlp net_{nullptr};
  torch::Tensor lower_, scale_;  // buffers: z = (x − lower)·scale − 1
  // mlp terminal cost: buffers (they follow the field's dtype and device, and
  // are not parameters, so the optimiser never sees them).
  std::vector<torch::Tensor> term_W_, term_b_;
  torch::Tensor term_lo_, term_hi_;
};
TORCH_MODULE(PinnField);

// Writes `field` as a self-contained TorchScript module (written with
// torch::jit::Module::define, so Python's torch.jit.load reads it too) with
// methods forward(xi, t) -> u and, for value_exp, neg_log(xi, t) -> −log φ.
// The file is written atomically.
void export_torchscript(PinnField& field, const std::string& path);

}  // namespace pirl::models
