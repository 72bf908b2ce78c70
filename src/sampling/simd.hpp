// Compilation helpers for the sampling hot loops.
#pragma once
#include <cmath>

// Hot loops are compiled for AVX-512, AVX2+FMA and the baseline; the loader
// picks one (ifunc). The build cannot assume -march=native, and auto-
// vectorised baseline SSE2 code is several times slower on these loops.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define PIRL_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define PIRL_CLONES
#endif
// Helpers inlined into the clones, so that each clone compiles them for its ISA.
#define PIRL_INLINE inline __attribute__((always_inline))
