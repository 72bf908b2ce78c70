#include "sampling/sampler_state.hpp"

#include <cstring>

namespace pirl::sampling {

namespace {
constexpr size_t kHeader = 12;  // units (int64), horizons (int32)
}

std::string sampler_state_bytes(const SamplerState& st) {
  std::string p;
  auto put = [&](const void* v, size_t n) { p.append(static_cast<const char*>(v), n); };
  const int64_t units = st.units;
  const int32_t horizons = st.horizons;
  put(&units, 8);
  put(&horizons, 4);
  put(st.done.data(), st.done.size());
  put(st.moments.data(), st.moments.size() * sizeof(double));
  return p;
}

std::optional<SamplerState> sampler_state_from_bytes(const std::string& p, std::string* why) {
  if (p.size() < kHeader) {
    *why = "truncated sampler state (" + std::to_string(p.size()) + " bytes)";
    return std::nullopt;
  }
  int64_t units = 0;
  int32_t horizons = 0;
  std::memcpy(&units, p.data(), 8);
  std::memcpy(&horizons, p.data() + 8, 4);
  if (units < 0 || horizons < 0 || units > (int64_t(1) << 40) ||
      p.size() != kHeader + size_t(units) + size_t(units) * size_t(horizons) * 4 * sizeof(double)) {
    *why = "inconsistent sizes in the sampler state";
    return std::nullopt;
  }
  SamplerState st;
  st.units = units;
  st.horizons = horizons;
  st.done.assign(p.begin() + kHeader, p.begin() + kHeader + units);
  st.moments.resize(size_t(units) * size_t(horizons) * 4);
  std::memcpy(st.moments.data(), p.data() + kHeader + units, st.moments.size() * sizeof(double));
  return st;
}

}  // namespace pirl::sampling
