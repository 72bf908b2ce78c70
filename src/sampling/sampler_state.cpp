#include <cstring>

#include "core/error.hpp"
#include "sampling/sampler_state.hpp"

namespace pirl::sampling {

std::string sampler_state_bytes(const SamplerState& st, uint64_t fingerprint) {
  std::string p = "PIRLSIM1";
  auto put = [&](const void* v, size_t n) { p.append(static_cast<const char*>(v), n); };
  const int64_t units = st.units;
  const int32_t horizons = st.horizons;
  put(&fingerprint, 8);
  put(&units, 8);
  put(&horizons, 4);
  put(st.done.data(), st.done.size());
  put(st.moments.data(), st.moments.size() * sizeof(double));
  return p;
}

SamplerState sampler_state_from_bytes(const std::string& p, uint64_t fingerprint, const std::string& file) {
  SamplerState st;
  if (p.size() < 28 || p.compare(0, 8, "PIRLSIM1") != 0) throw InputError(file + ": not a pirl simulate checkpoint");
  uint64_t fp = 0;
  int64_t units = 0;
  int32_t horizons = 0;
  std::memcpy(&fp, p.data() + 8, 8);
  std::memcpy(&units, p.data() + 16, 8);
  std::memcpy(&horizons, p.data() + 24, 4);
  if (fp != fingerprint)
    throw InputError("--resume: " + file + " belongs to a different run (config, --set or --seed changed)");
  if (units < 0 || horizons < 0 || units > (int64_t(1) << 40) ||
      p.size() != 28 + size_t(units) + size_t(units) * size_t(horizons) * 4 * sizeof(double))
    throw InputError(file + ": inconsistent sizes");
  st.units = units;
  st.horizons = horizons;
  st.done.assign(p.begin() + 28, p.begin() + 28 + units);
  st.moments.resize(size_t(units) * size_t(horizons) * 4);
  std::memcpy(st.moments.data(), p.data() + 28 + units, st.moments.size() * sizeof(double));
  return st;
}

}  // namespace pirl::sampling
