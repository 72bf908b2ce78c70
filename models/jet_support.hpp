// Which encoders the fused third-order jet (models/jet.hpp, mlp_jet3_fused)
// evaluates, without LibTorch's headers: for config validation and the
// resource estimate.
#pragma once
#include <cstdint>
#include <string>

#include "core/choices.hpp"

namespace pirl::models {

// The most inputs the third-order jet takes: it carries 1 + d + d(d+1)/2 + d
// streams per neuron.
constexpr int64_t kJet3MaxInputs = 8;

// Whether an MLP with this activation and number of inputs is supported; if
// not, `why` (when given) says what is not.
bool jet3_supports(Activation activation, int64_t inputs, std::string* why = nullptr);

}  // namespace pirl::models
