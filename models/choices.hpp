// The models' choice enums and their string forms (core/enum_names.hpp),
// without LibTorch's headers: the options structs of training and features
// name them.
#pragma once
#include <array>

#include "core/choices.hpp"
#include "core/enum_names.hpp"

namespace pirl::models {

// Initial weights of the linear layers (biases start at zero).
enum class Init { glorot_uniform, glorot_normal };
constexpr std::array<EnumName<Init>, 2> enum_names(Init) {
  return {{{Init::glorot_uniform, "glorot_uniform"}, {Init::glorot_normal, "glorot_normal"}}};
}

// How the MLP output n(z) becomes the field u(ξ, t).
//   identity      u = n
//   value_exp     φ = exp(−g), g = r_T(ξ) + (T − t)·n: φ(·, T) = exp(−r_T) holds
//                 exactly and g = V = −log φ is learned on an O(1) scale, so a
//                 φ of 1e-3 keeps the relative accuracy of a φ of 1.
//   safety_linear F = 1 − t·n: F(·, 0) = 1 holds exactly (F is then
//                 unconstrained in sign; the data and PDE keep it in [0, 1]).
enum class OutputTransform { identity, value_exp, safety_linear };
constexpr std::array<EnumName<OutputTransform>, 3> enum_names(OutputTransform) {
  return {{{OutputTransform::identity, "identity"},
           {OutputTransform::value_exp, "value_exp"},
           {OutputTransform::safety_linear, "safety_linear"}}};
}

// How input derivatives are computed: nested autograd, the fused jet
// (models/jet.hpp), or `automatic` ("auto"): the jet where it supports the
// network, else autograd.
enum class Derivatives { automatic, autograd, jet };
constexpr std::array<EnumName<Derivatives>, 3> enum_names(Derivatives) {
  return {{{Derivatives::automatic, "auto"}, {Derivatives::autograd, "autograd"}, {Derivatives::jet, "jet"}}};
}

// The fused jet's modes (see mlp_jet_autograd, models/pinn.hpp): they differ
// in their streams. Listed as `pirl bench` lists second_order.
enum class JetMode { diagonal, weighted, generator };
constexpr std::array<EnumName<JetMode>, 3> enum_names(JetMode) {
  return {{{JetMode::generator, "generator"}, {JetMode::weighted, "weighted"}, {JetMode::diagonal, "diagonal"}}};
}

}  // namespace pirl::models
