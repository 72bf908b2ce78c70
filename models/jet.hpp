// Fused derivative jet of the PINN MLP: the value, all first derivatives and
// the diagonal second derivatives the PDE residual needs, in one blocked pass
// with a hand-written backward for the parameters.
//
// It computes exactly what mlp_jet_autograd (models/pinn.hpp) computes, but
// instead of nested autograd graphs (three to four graph traversals over
// unfused (streams x points x width) tensors) it carries value, first- and
// second-derivative streams layer by layer through small register-tiled GEMMs
// over blocks of points that stay in cache. The result is a single
// torch::autograd::Function: the residual and the loss are still composed
// from its outputs with ordinary tensor ops and autograd does the rest.
//
// Contract and limits:
//  - z (N x d) holds collocation points. The gradient with respect to z is
//    not computed: z must not require grad (checked). Parameters may.
//  - Backward is first order only: the gradients it returns are not
//    themselves differentiable (no double backward through the jet).
//  - float32 and float64 on the CPU; activations tanh, sin, softplus; any
//    depth and width; 0 <= q <= d.
//  - Per-point weights w (N x q) select the weighted mode: one stream
//    carries sum_j w_j d^2u/dz_j^2 through the layers (the chain rule is
//    linear in the second-order streams, and w does not change from layer to
//    layer), which is all a diagonal-generator PDE residual needs.
#pragma once
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "models/jet_support.hpp"
#include "models/pinn.hpp"

namespace pirl::models {

// Instruction set of the fused kernels. `automatic` takes the widest the CPU
// has; the others exist so that tests can check every variant.
enum class JetIsa { automatic, generic, avx2, avx512 };
bool jet_isa_available(JetIsa isa);
// The variant `automatic` resolves to on this CPU: the widest it has, or the
// one the environment variable PIRL_JET_ISA names (generic, avx2, avx512;
// InputError when unknown or not on this CPU).
JetIsa jet_isa_selected();
std::string to_string(JetIsa isa);

// Same contract and modes as mlp_jet_autograd (models/pinn.hpp): value
// (N x 1), grad (N x d), hess_diag (N x q), differentiable with respect to
// the network parameters; with `weights` (N x q, no gradient), hess_weighted
// (N x 1) instead; with `first_order` (N x d) too, the generator (N x 1) and
// grad along the q second-order inputs only. Streams per neuron: 1 + d + q
// (diagonal), 2 + d (weighted), 2 + q (generator): for d = 3 inputs and
// q = 2 that is 6, 5 and 4, and the GEMM work scales with it.
MlpJet mlp_jet_fused(PinnMlp& net, const torch::Tensor& z, int64_t q, JetIsa isa = JetIsa::automatic,
                     const torch::Tensor& weights = {}, const torch::Tensor& first_order = {});

// Whether mlp_jet_fused can evaluate networks built from `options` with q
// second-order inputs; if not, `why` (when given) says what is unsupported.
bool jet_supports(const PinnOptions& options, int64_t q, std::string* why = nullptr);

// ---------------------------------------------------------------------------
// Path selection (config key train.derivatives).

enum class DerivativePath { autograd, jet };

// Resolves the requested path (train.derivatives) once, where the config is
// validated:
//  - autograd: autograd;
//  - jet: jet, or pirl::InputError naming train.derivatives when the model
//    is unsupported (the CLI exits with 2);
//  - automatic: jet when supported, else autograd with a notice on `log`.
// The fused jet is a CPU kernel: on any other `device` the network is
// unsupported.
DerivativePath resolve_derivatives(const PinnOptions& options, int64_t q, Derivatives requested,
                                   std::ostream* log, c10::Device device = c10::kCPU);
// The jet by the chosen path (weights, first_order: as for mlp_jet_autograd).
MlpJet mlp_jet(PinnMlp& net, const torch::Tensor& z, int64_t q, DerivativePath path,
               const torch::Tensor& weights = {}, const torch::Tensor& first_order = {});
// Convenience for one-off calls: resolves `derivatives` and evaluates.
MlpJet mlp_jet(PinnMlp& net, const torch::Tensor& z, int64_t q, Derivatives derivatives, std::ostream* log);

// ---------------------------------------------------------------------------
// Third-order jet of a multi-output MLP (a feature encoder, d inputs, K
// outputs): what the tangential comparison-theorem loss needs, the gradients
// of a_i = ∇p_iᵀΣ∇p_i and of the drift ∇p_i·f + ½Σ:∇²p_i, in one pass.
struct EncoderJet {
  torch::Tensor value;    // N x K
  torch::Tensor grad;     // N x K x d: ∂u_o/∂z_j
  torch::Tensor hess;     // N x K x d x d (symmetric): ∂²u_o/∂z_j∂z_k
  torch::Tensor op_grad;  // N x K x d: ∂/∂z_j (M : ∇²u_o)
};

// The same quantities by nested autograd (the reference; every output stays
// differentiable with respect to the parameters). M: a constant d x d
// operator (its symmetric part is used), no gradient.
EncoderJet mlp_jet3_autograd(PinnMlp& net, const torch::Tensor& z, const torch::Tensor& M);

// The fused kernel (jet3.inc): 1 + d + d(d+1)/2 + d streams per neuron through
// the layers, blocked over points, with a hand-written backward for the
// parameters; same contract as mlp_jet_fused (z must not require grad, CPU,
// float32/float64, tanh/sin/softplus), d <= 8 inputs.
EncoderJet mlp_jet3_fused(PinnMlp& net, const torch::Tensor& z, const torch::Tensor& M,
                          JetIsa isa = JetIsa::automatic);
bool jet3_supports(const PinnOptions& options, std::string* why = nullptr);

// JetMode: models/choices.hpp.

// Floating-point operations of one fused jet forward plus its backward on
// n_points points, counted analytically from the layer shapes (multiply-adds
// count two; the activation's transcendental work is not counted). Used to
// report achieved GFLOP/s for either path.
double jet_flops(const PinnOptions& options, int64_t q, int64_t n_points, JetMode mode = JetMode::diagonal);

}  // namespace pirl::models
