// core/machine.hpp: the heap policy that keeps tensor-sized allocations out
// of mmap (so an autograd step does not pay page faults for each
// intermediate), and the machine description used in reports.
#include <gtest/gtest.h>

#include <malloc.h>

#include <cstdlib>
#include <vector>

#include "core/machine.hpp"

namespace pirl {
namespace {

TEST(Machine, TensorSizedBlocksComeFromTheHeapAfterTuning) {
#if defined(__GLIBC__)
  for (const char* v : {"MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_"})
    if (std::getenv(v)) GTEST_SKIP() << v << " is set: the user's policy wins";
  tune_heap_for_tensors();
  // 1100 points x 32 units x 4 streams in float32: 550 KiB, above glibc's
  // default 128 KiB mmap threshold.
  const size_t bytes = 1100 * 32 * 4 * sizeof(float);
  const size_t before = mallinfo2().hblks;
  std::vector<void*> blocks;
  for (int i = 0; i < 8; ++i) blocks.push_back(std::malloc(bytes));
  const size_t during = mallinfo2().hblks;
  for (void* p : blocks) std::free(p);
  EXPECT_EQ(during, before) << "tensor-sized blocks were mmap'ed";
  // Freed memory stays in the heap: a second round reuses it.
  const size_t arena = mallinfo2().arena;
  for (int i = 0; i < 8; ++i) blocks[size_t(i)] = std::malloc(bytes);
  EXPECT_EQ(mallinfo2().arena, arena);
  for (void* p : blocks) std::free(p);
#else
  GTEST_SKIP() << "glibc only";
#endif
}

TEST(Machine, DescribesTheCpu) { EXPECT_FALSE(cpu_model_name().empty()); }

}  // namespace
}  // namespace pirl
