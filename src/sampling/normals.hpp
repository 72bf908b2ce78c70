// Fast standard normals from the counter-based Philox4x32-10 stream.
//
// Each 128-bit Philox block (counter = (index, stream), key = seed; the same
// layout as pirl::RandomStream) gives two uniform pairs and so four normals
// by Box–Muller. The batch kernel runs Philox on 8 blocks at once, maps the
// bits to (0,1) exactly and evaluates log / sincos with branch-free
// polynomials (relative error < 1e-14), so the compiler vectorises the whole
// chain. Hot loops are compiled for x86-64-v4/v3 and baseline and picked at
// load time (target_clones), since the build cannot assume -march=native.
#pragma once
#include <cstddef>
#include <cstdint>

namespace pirl::sampling {

// Philox blocks one batch uses; fills always consume whole batches, so the
// stream position after a fill depends only on how many normals were asked for.
inline constexpr uint64_t kNormalBatchBlocks = 8;
inline constexpr std::size_t kNormalsPerBatch = 4 * kNormalBatchBlocks;  // 32

// Fills out[0, count) with standard normals from Philox blocks
// [first_block, first_block + blocks_for(count)) of stream (seed, stream).
// Within a batch of 8 blocks (lanes l = 0..7, block first_block + 8g + l) the
// order is: r₁cosθ₁ of the 8 lanes, r₁sinθ₁, r₂cosθ₂, r₂sinθ₂, where pair 1
// uses words (0, 1) and pair 2 words (2, 3) of the block; u₁ = (w + ½)/2³²,
// θ = quadrant (top 2 bits of the second word) · π/2 + the low 30 bits mapped
// onto (−π/4, π/4).
void fill_normals(uint64_t seed, uint64_t stream, uint64_t first_block, double* out, std::size_t count);

inline uint64_t normal_blocks_for(std::size_t count) {
  return uint64_t((count + kNormalsPerBatch - 1) / kNormalsPerBatch) * kNormalBatchBlocks;
}

// Sequential view: successive fills continue the same (seed, stream).
class NormalStream {
 public:
  NormalStream(uint64_t seed, uint64_t stream, uint64_t first_block = 0)
      : seed_(seed), stream_(stream), block_(first_block) {}
  void fill(double* out, std::size_t count) {
    fill_normals(seed_, stream_, block_, out, count);
    block_ += normal_blocks_for(count);
    drawn_ += count;
  }
  uint64_t drawn() const { return drawn_; }
  // The stream `blocks` Philox blocks ahead (its own count), and skipping
  // this one past blocks it did not fill itself (`count` normals).
  NormalStream ahead(uint64_t blocks) const { return NormalStream(seed_, stream_, block_ + blocks); }
  void skip(uint64_t blocks, uint64_t count) {
    block_ += blocks;
    drawn_ += count;
  }

 private:
  uint64_t seed_, stream_, block_;
  uint64_t drawn_ = 0;
};

// Scalar versions of the kernel's polynomial log and sincos (for tests).
double fast_log(double u);
void fast_sincos_quadrant(uint32_t bits, double* c, double* s);

// Normals per second of fill_normals alone on the calling thread (generates
// about `count` normals into a small buffer that stays in cache).
double measure_normal_throughput(std::size_t count);

}  // namespace pirl::sampling
