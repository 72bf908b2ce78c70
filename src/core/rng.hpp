// Counter-based random numbers: Philox4x32-10 (Salmon et al., SC'11).
//
// A draw is a pure function of (seed, stream, index), so results do not depend
// on how work is split across threads or processes: give every independent
// unit of work (a path, a path block) its own stream id.
#pragma once
#include <array>
#include <vector>
#include <utility>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

namespace pirl {

struct Philox4x32 {
  using Block = std::array<uint32_t, 4>;

  // One 128-bit output block for the 128-bit counter (c0..c3) and 64-bit key.
  static inline Block generate(Block ctr, uint64_t key) {
    uint32_t k0 = uint32_t(key), k1 = uint32_t(key >> 32);
    for (int r = 0; r < 10; ++r) {
      uint64_t p0 = uint64_t(0xD2511F53u) * ctr[0];
      uint64_t p1 = uint64_t(0xCD9E8D57u) * ctr[2];
      uint32_t hi0 = uint32_t(p0 >> 32), lo0 = uint32_t(p0);
      uint32_t hi1 = uint32_t(p1 >> 32), lo1 = uint32_t(p1);
      ctr = {hi1 ^ ctr[1] ^ k0, lo1, hi0 ^ ctr[3] ^ k1, lo0};
      k0 += 0x9E3779B9u;
      k1 += 0xBB67AE85u;
    }
    return ctr;
  }
};

// Maps 32 random bits to a double in the open interval (0, 1).
inline double uint32_to_open01(uint32_t u) { return (double(u) + 0.5) * (1.0 / 4294967296.0); }

// Sequential view of one (seed, stream) Philox stream: uniforms and standard
// normals (Box–Muller, both outputs used). Position `index` counts 128-bit blocks.
class RandomStream {
 public:
  RandomStream(uint64_t seed, uint64_t stream, uint64_t index = 0)
      : seed_(seed), stream_(stream), index_(index) {}

  double uniform() {
    if (pos_ == 4) refill();
    return uint32_to_open01(buf_[pos_++]);
  }

  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1 = uniform(), u2 = uniform();
    double r = std::sqrt(-2.0 * std::log(u1));
    double th = 6.283185307179586 * u2;
    spare_ = r * std::sin(th);
    has_spare_ = true;
    return r * std::cos(th);
  }

  void fill_normal(double* out, std::size_t n) {
    for (std::size_t i = 0; i < n; ++i) out[i] = normal();
  }

  uint64_t seed() const { return seed_; }
  uint64_t stream() const { return stream_; }

 private:
  void refill() {
    buf_ = Philox4x32::generate({uint32_t(index_), uint32_t(index_ >> 32), uint32_t(stream_),
                                 uint32_t(stream_ >> 32)},
                                seed_);
    ++index_;
    pos_ = 0;
  }

  uint64_t seed_, stream_, index_;
  Philox4x32::Block buf_{};
  int pos_ = 4;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// 0..n-1 in a random order that depends only on (seed, stream): Fisher–Yates
// on one Philox stream.
inline std::vector<int64_t> shuffled_indices(int64_t n, uint64_t seed, uint64_t stream) {
  std::vector<int64_t> perm(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) perm[size_t(i)] = i;
  RandomStream rng(seed, stream);
  for (int64_t j = n - 1; j > 0; --j) {
    const int64_t r = std::min<int64_t>(j, int64_t(rng.uniform() * double(j + 1)));
    std::swap(perm[size_t(j)], perm[size_t(r)]);
  }
  return perm;
}

}  // namespace pirl
