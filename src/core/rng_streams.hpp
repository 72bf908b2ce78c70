// The registry of Philox stream ids (core/rng.hpp): every independent use of
// randomness draws from (run seed, its own stream id), so no two uses share
// draws and none depends on how work is split. The values are fixed: a
// changed id changes every result drawn from it.
#pragma once
#include <cstdint>

namespace pirl::streams {

// ---- sampling and reduction: two 32-bit indices

// Monte Carlo paths: one stream per work unit (start state s, path block b).
constexpr uint64_t sampler_unit(uint64_t start, uint64_t block) { return (start << 32) | block; }
// Reduction: the states sampled around level set l of feature i.
constexpr uint64_t reduction_level(uint64_t feature, uint64_t level) { return (feature << 32) | level; }

// ---- control: a 16-bit tag, then three 16-bit indices

constexpr uint64_t control_stream(uint64_t tag, uint64_t a, uint64_t b, uint64_t c) {
  return (tag << 48) | ((a & 0xFFFF) << 32) | ((b & 0xFFFF) << 16) | (c & 0xFFFF);
}
constexpr uint64_t kClosedLoopTag = 0x434C;   // "CL": closed-loop rollouts (start, block)
constexpr uint64_t kNaiveTag = 0x5049;        // "PI": uncontrolled path-integral estimates (state, replication, block)
constexpr uint64_t kImportanceTag = 0x4953;   // "IS": importance-sampled estimates (state, replication, block)

// ---- the PINN (models/, training/)

constexpr uint64_t kPinnInit = 0x5049'4e4e'0000'0000ULL;     // "PINN" + layer: initial weights of each layer
constexpr uint64_t kCollocation = 0x434f'4c4c'0000'0000ULL;  // "COLL" + epoch: the collocation set of each epoch
constexpr uint64_t kStateEval = 0x57A7E;                     // states of the state-space evaluation (state_eval)
constexpr uint64_t kFullCheck = 0xF0C4;                      // states of the full-dimensional check (full_check)
// The full-dimensional check's Monte Carlo runs under seed ^ kFullCheckSeed,
// so its paths are independent of the training data's.
constexpr uint64_t kFullCheckSeed = 0xF011'C4EC'0000'0000ULL;

// ---- feature learning (features/)

constexpr uint64_t kSobolScramble = 0x50B01;           // the polish's Sobol states: matrix scramble and shift
constexpr uint64_t kMinibatch = 0x5EA7;                // + epoch: the Adam phase's minibatch permutation
constexpr uint64_t kPolishSubset = 0x9011;             // the polish's subset of the training states
constexpr uint64_t kPolishDecoderFit = 0xDEC0'0000ULL;  // + 1024·fit + start: jitter of the polish's decoder fits
// The decoder refit: its L-BFGS subset of states, and (+ epoch) its Adam
// minibatch permutations; a refit runs one or the other, never both.
constexpr uint64_t kRefit = 0x2EF17;
constexpr uint64_t kRefitStarts = 0x2EF1'7000ULL;      // + start: jitter of the refit's L-BFGS starts

// ---- the features stage (src/pipeline/features.cpp, features_loop.cpp)

constexpr uint64_t kFeatureStates = 0xFEA7;     // uniform training states in the box
constexpr uint64_t kHeldOutSplit = 0x5917;      // the permutation that splits training and held-out states
constexpr uint64_t kDecoderRangeCheck = 0xB0C5;  // uniform points of the learned features' box (decoder range)

}  // namespace pirl::streams
