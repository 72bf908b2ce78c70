// A sampler's finished work (SamplerState) as the payload of a "simulate"
// checkpoint (core/checkpoint.hpp, which carries the kind, format version
// and the run's fingerprint): units, horizons, the done flags, then the
// units' moments.
#pragma once
#include <optional>
#include <string>

#include "sampling/sampler.hpp"

namespace pirl::sampling {

inline constexpr const char* kSimulateCheckpointKind = "simulate";
inline constexpr uint32_t kSimulateCheckpointVersion = 1;

std::string sampler_state_bytes(const SamplerState& st);
// nullopt, with `why`, when the bytes are not such a state.
std::optional<SamplerState> sampler_state_from_bytes(const std::string& bytes, std::string* why);

}  // namespace pirl::sampling
