// The autoencoder-like network of the paper's feature-identification section:
// an encoder p_θ: R^n -> R^k (the features ξ̂ = p_θ(x)) and a decoder
// g_θ: R^k -> R (the cost or barrier r̂(ξ̂)), both plain MLPs (models/pinn.hpp)
// with configurable hidden layers — the paper's [16], [16, 64, 16],
// [16, 64, 128, 64, 16], ... — and a smooth activation, so that the
// comparison-theorem coefficients (Jacobian and Hessian of p_θ) exist.
// States are normalised to [-1, 1] over the training box inside the encoder.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "models/pinn.hpp"

namespace pirl::models {

struct AutoencoderOptions {
  int64_t n = 3;                               // state dimension
  int64_t k = 2;                               // feature dimension
  std::vector<int64_t> encoder = {100, 10};    // hidden widths of p_θ
  std::vector<int64_t> decoder = {10, 100};    // hidden widths of g_θ
  Activation activation = Activation::tanh;
  std::vector<double> lower, upper;            // the training box (n entries each)
  // The initial weights' seed: a generator of its own, the encoder's draws
  // then the decoder's (the weights the global generator gives right after
  // it is seeded with `seed`); unset: torch's global generator, as it is.
  std::optional<uint64_t> seed;
};

class FeatureAutoencoderImpl : public torch::nn::Module {
 public:
  explicit FeatureAutoencoderImpl(const AutoencoderOptions& options);

  torch::Tensor encode(const torch::Tensor& x);    // (B×n) -> (B×k) = encoder(normalise(x))
  torch::Tensor normalise(const torch::Tensor& x);  // the encoder's input z = (x - centre) * input_scale
  const torch::Tensor& input_scale() const { return inv_half_; }  // (1×n): dz_j/dx_j
  torch::Tensor decode(const torch::Tensor& xi);   // (B×k) -> (B×1)
  const AutoencoderOptions& options() const { return options_; }
  PinnMlp& encoder() { return encoder_; }
  PinnMlp& decoder() { return decoder_; }

 private:
  AutoencoderOptions options_;
  PinnMlp encoder_{nullptr}, decoder_{nullptr};
  torch::Tensor centre_, inv_half_;  // buffers: z = (x - centre) * inv_half
};
TORCH_MODULE(FeatureAutoencoder);

// TorchScript with forward(x: (B×n)) -> ξ̂ (B×k) (the feature map) and
// decode(xi) -> r̂ (B×1) (layers DW0, Db0, ...); attributes n, k, activation,
// the buffer `centre` (the box centre, a start point for inverting p) and,
// when given, the buffers xi_lower / xi_upper (float64, k entries: the range
// of ξ̂ over the training states, the domain on which the decoder is a
// cost). Loadable with torch.jit.load, as a `features.type = "torchscript"`
// feature map and, with the range, as a `cost.type = "decoder"` cost.
void export_encoder_torchscript(FeatureAutoencoder& ae, const std::string& path,
                                const std::vector<double>& xi_lower = {}, const std::vector<double>& xi_upper = {});

}  // namespace pirl::models
