// The stream-id registry: the ids are frozen (results are drawn from them)
// and the plain ids are distinct.
#include <set>

#include <gtest/gtest.h>

#include "core/rng_streams.hpp"

namespace pirl {
namespace {

TEST(RngStreams, LayoutsAndValuesAreFrozen) {
  EXPECT_EQ(streams::sampler_unit(3, 5), (uint64_t(3) << 32) | 5u);
  EXPECT_EQ(streams::reduction_level(1, 7), (uint64_t(1) << 32) | 7u);
  EXPECT_EQ(streams::control_stream(streams::kClosedLoopTag, 1, 2, 3), 0x434C'0001'0002'0003ULL);
  EXPECT_EQ(streams::control_stream(0x4953, 0x1'0001, 2, 3), 0x4953'0001'0002'0003ULL);  // 16-bit fields
  EXPECT_EQ(streams::kPinnInit, 0x5049'4e4e'0000'0000ULL);
  EXPECT_EQ(streams::kCollocation, 0x434f'4c4c'0000'0000ULL);
  const std::set<uint64_t> plain = {streams::kStateEval,    streams::kSobolScramble,  streams::kMinibatch,
                                    streams::kPolishSubset, streams::kPolishDecoderFit, streams::kRefit,
                                    streams::kRefitStarts,  streams::kFeatureStates,  streams::kHeldOutSplit,
                                    streams::kDecoderRangeCheck};
  EXPECT_EQ(plain.size(), 10u);
  EXPECT_EQ(streams::kStateEval, 0x57A7Eu);
  EXPECT_EQ(streams::kFeatureStates, 0xFEA7u);
  EXPECT_EQ(streams::kHeldOutSplit, 0x5917u);
  EXPECT_EQ(streams::kDecoderRangeCheck, 0xB0C5u);
}

}  // namespace
}  // namespace pirl
