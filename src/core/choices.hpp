// Choices that several libraries share: the networks' activation (models,
// the decoder evaluator in systems) and the floating-point type of a
// training (training, features, bench).
#pragma once
#include <array>

#include "core/enum_names.hpp"

namespace pirl {

enum class Activation { tanh, sin, softplus, gelu };
constexpr std::array<EnumName<Activation>, 4> enum_names(Activation) {
  return {{{Activation::tanh, "tanh"}, {Activation::sin, "sin"}, {Activation::softplus, "softplus"},
           {Activation::gelu, "gelu"}}};
}

enum class FloatType { float32, float64 };
constexpr std::array<EnumName<FloatType>, 2> enum_names(FloatType) {
  return {{{FloatType::float32, "float32"}, {FloatType::float64, "float64"}}};
}

}  // namespace pirl
