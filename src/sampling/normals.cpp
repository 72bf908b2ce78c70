#include "sampling/normals.hpp"

#include <chrono>
#include <cstring>
#include <vector>

#include "sampling/simd.hpp"

namespace pirl::sampling {

namespace {

constexpr int kW = int(kNormalBatchBlocks);  // lanes: Philox blocks per batch
constexpr double kLn2 = 0.6931471805599453;
constexpr double kHalfPi = 1.5707963267948966;
constexpr double kTwo52 = 4503599627370496.0;

PIRL_INLINE double from_bits(uint64_t b) {
  double d;
  std::memcpy(&d, &b, sizeof d);
  return d;
}
PIRL_INLINE uint64_t to_bits(double d) {
  uint64_t b;
  std::memcpy(&b, &d, sizeof b);
  return b;
}

// Exact uint32 -> double through the 2^52 trick, which vectorises on AVX2
// (there is no packed unsigned conversion before AVX-512).
PIRL_INLINE double u32_to_double(uint64_t w) { return from_bits(0x4330000000000000ull | w) - kTwo52; }

// ln u for a positive normal double: u = 2^e m with m in [√½, √2), then
// ln m = 2 atanh(s), s = (m-1)/(m+1), |s| <= 0.1716; the series to s^19 is
// accurate to ~1e-17 relative.
PIRL_INLINE double log_poly(double u) {
  uint64_t b = to_bits(u);
  double m = from_bits((b & 0x000FFFFFFFFFFFFFull) | 0x3FF0000000000000ull);
  double e = from_bits(0x4330000000000000ull | (b >> 52)) - (kTwo52 + 1023.0);
  const bool big = m > 1.4142135623730951;
  m = big ? 0.5 * m : m;
  e = big ? e + 1.0 : e;
  const double s = (m - 1.0) / (m + 1.0);
  const double s2 = s * s;
  double p = 1.0 / 19;
  p = p * s2 + 1.0 / 17;
  p = p * s2 + 1.0 / 15;
  p = p * s2 + 1.0 / 13;
  p = p * s2 + 1.0 / 11;
  p = p * s2 + 1.0 / 9;
  p = p * s2 + 1.0 / 7;
  p = p * s2 + 1.0 / 5;
  p = p * s2 + 1.0 / 3;
  p = p * s2 + 1.0;
  return e * kLn2 + 2.0 * s * p;
}

// √y for y > 0 by Newton on 1/√y from a bit-trick start (4 steps, ~1 ulp).
// std::sqrt would do, but its errno path blocks vectorisation and the build
// does not pass -fno-math-errno.
PIRL_INLINE double sqrt_newton(double y) {
  double x = from_bits(0x5FE6EB50C7B537A9ull - (to_bits(y) >> 1));
  const double h = 0.5 * y;
  x = x * (1.5 - h * x * x);
  x = x * (1.5 - h * x * x);
  x = x * (1.5 - h * x * x);
  x = x * (1.5 - h * x * x);
  return y * x;
}

// (cos θ, sin θ) for θ = q·π/2 + φ, q = top two bits of w, φ = the low 30
// bits mapped onto (−π/4, π/4): θ is uniform on the circle, and the Taylor
// series on |φ| < π/4 (to φ^15 and φ^16) are accurate to ~1e-16.
PIRL_INLINE void sincos_quadrant(uint64_t w, double& c_out, double& s_out) {
  const uint64_t q = w >> 30;
  const double x = (u32_to_double(w & 0x3FFFFFFFull) + 0.5) * (1.0 / 1073741824.0);
  const double f = (x - 0.5) * kHalfPi;
  const double f2 = f * f;
  double sp = -1.0 / 1307674368000.0;
  sp = sp * f2 + 1.0 / 6227020800.0;
  sp = sp * f2 - 1.0 / 39916800.0;
  sp = sp * f2 + 1.0 / 362880.0;
  sp = sp * f2 - 1.0 / 5040.0;
  sp = sp * f2 + 1.0 / 120.0;
  sp = sp * f2 - 1.0 / 6.0;
  sp = sp * f2 + 1.0;
  const double s = f * sp;
  double c = 1.0 / 20922789888000.0;
  c = c * f2 - 1.0 / 87178291200.0;
  c = c * f2 + 1.0 / 479001600.0;
  c = c * f2 - 1.0 / 3628800.0;
  c = c * f2 + 1.0 / 40320.0;
  c = c * f2 - 1.0 / 720.0;
  c = c * f2 + 1.0 / 24.0;
  c = c * f2 - 1.0 / 2.0;
  c = c * f2 + 1.0;
  const bool odd = (q & 1) != 0;
  const double sign = (q & 2) != 0 ? -1.0 : 1.0;
  c_out = sign * (odd ? -s : c);
  s_out = sign * (odd ? c : s);
}

// One batch: Philox on kW consecutive blocks, then Box–Muller on both word pairs.
PIRL_INLINE void normal_batch(uint32_t k0, uint32_t k1, uint32_t s_lo, uint32_t s_hi, uint64_t block,
                              double* out) {
  uint32_t c0[kW], c1[kW], c2[kW], c3[kW];
  for (int l = 0; l < kW; ++l) {
    // One lane = one Philox4x32-10 block; the rounds unroll and the lane
    // loop vectorises (vpmuludq).
    const uint64_t idx = block + uint64_t(l);
    uint32_t x0 = uint32_t(idx), x1 = uint32_t(idx >> 32), x2 = s_lo, x3 = s_hi;
    uint32_t ka = k0, kb = k1;
    for (int r = 0; r < 10; ++r) {
      const uint64_t p0 = uint64_t(0xD2511F53u) * uint64_t(x0);
      const uint64_t p1 = uint64_t(0xCD9E8D57u) * uint64_t(x2);
      const uint32_t n0 = uint32_t(p1 >> 32) ^ x1 ^ ka;
      const uint32_t n2 = uint32_t(p0 >> 32) ^ x3 ^ kb;
      x1 = uint32_t(p1);
      x3 = uint32_t(p0);
      x0 = n0;
      x2 = n2;
      ka += 0x9E3779B9u;
      kb += 0xBB67AE85u;
    }
    c0[l] = x0;
    c1[l] = x1;
    c2[l] = x2;
    c3[l] = x3;
  }
  for (int l = 0; l < kW; ++l) {
    const double u1 = (u32_to_double(c0[l]) + 0.5) * (1.0 / 4294967296.0);
    const double r = sqrt_newton(-2.0 * log_poly(u1));
    double c, s;
    sincos_quadrant(c1[l], c, s);
    out[l] = r * c;
    out[kW + l] = r * s;
  }
  for (int l = 0; l < kW; ++l) {
    const double u1 = (u32_to_double(c2[l]) + 0.5) * (1.0 / 4294967296.0);
    const double r = sqrt_newton(-2.0 * log_poly(u1));
    double c, s;
    sincos_quadrant(c3[l], c, s);
    out[2 * kW + l] = r * c;
    out[3 * kW + l] = r * s;
  }
}

PIRL_CLONES void fill_normals_impl(uint64_t seed, uint64_t stream, uint64_t first_block, double* out,
                                   std::size_t count) {
  const uint32_t k0 = uint32_t(seed), k1 = uint32_t(seed >> 32);
  const uint32_t s_lo = uint32_t(stream), s_hi = uint32_t(stream >> 32);
  const std::size_t full = count / kNormalsPerBatch;
  uint64_t block = first_block;
  for (std::size_t g = 0; g < full; ++g, block += kNormalBatchBlocks)
    normal_batch(k0, k1, s_lo, s_hi, block, out + g * kNormalsPerBatch);
  const std::size_t rest = count - full * kNormalsPerBatch;
  if (rest) {
    double tmp[kNormalsPerBatch];
    normal_batch(k0, k1, s_lo, s_hi, block, tmp);
    std::memcpy(out + full * kNormalsPerBatch, tmp, rest * sizeof(double));
  }
}

}  // namespace

void fill_normals(uint64_t seed, uint64_t stream, uint64_t first_block, double* out, std::size_t count) {
  fill_normals_impl(seed, stream, first_block, out, count);
}

double fast_log(double u) { return log_poly(u); }

void fast_sincos_quadrant(uint32_t bits, double* c, double* s) { sincos_quadrant(bits, *c, *s); }

double measure_normal_throughput(std::size_t count) {
  std::vector<double> buf(4096);
  const std::size_t rounds = std::max<std::size_t>(1, count / buf.size());
  volatile double sink = 0;
  auto t0 = std::chrono::steady_clock::now();
  uint64_t block = 0;
  for (std::size_t i = 0; i < rounds; ++i) {
    fill_normals(12345, 99, block, buf.data(), buf.size());
    block += normal_blocks_for(buf.size());
    sink = sink + buf[i % buf.size()];
  }
  double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return double(rounds * buf.size()) / s;
}

}  // namespace pirl::sampling
