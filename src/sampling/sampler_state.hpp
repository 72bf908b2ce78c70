// A sampler's finished work (SamplerState) as bytes, for a checkpoint:
// "PIRLSIM1", the run's fingerprint (a resume must be the same run), units,
// horizons, the done flags, then the units' moments.
#pragma once
#include <cstdint>
#include <string>

#include "sampling/sampler.hpp"

namespace pirl::sampling {

std::string sampler_state_bytes(const SamplerState& st, uint64_t fingerprint);
// Throws InputError naming `file` when the bytes are not such a state or
// belong to another fingerprint.
SamplerState sampler_state_from_bytes(const std::string& bytes, uint64_t fingerprint, const std::string& file);

}  // namespace pirl::sampling
