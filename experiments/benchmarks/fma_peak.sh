#!/bin/sh
# Float32 FMA peak of one core: 12 independent multiply-add chains of the
# widest vectors the CPU has (AVX-512 or AVX2), 2.4e9 vector FMAs. The
# ceiling against which the fused jet's GFLOP/s (`pirl bench
# experiments/benchmarks/pinn_step.json`) is read; the VM reports no cycle
# counters, so this is also the only measure of the clock it really runs at.
#
# usage: experiments/benchmarks/fma_peak.sh [CXX]   (default c++)
set -eu
CXX=${1:-c++}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
if grep -q avx512f /proc/cpuinfo; then isa=avx512; flags="-mavx512f -mfma"; lanes=16; else isa=avx2; flags="-mavx2 -mfma"; lanes=8; fi
cat > "$dir/peak.cpp" <<CPP
#include <immintrin.h>
#include <chrono>
#include <cstdio>
#if $lanes == 16
typedef __m512 V;
#define SET1 _mm512_set1_ps
#define FMA _mm512_fmadd_ps
#define STORE _mm512_storeu_ps
#else
typedef __m256 V;
#define SET1 _mm256_set1_ps
#define FMA _mm256_fmadd_ps
#define STORE _mm256_storeu_ps
#endif
int main() {
  V a[12], x = SET1(0.999999f), y = SET1(1e-7f);
  for (int i = 0; i < 12; ++i) a[i] = SET1(float(i));
  const long iters = 400000000L / ($lanes / 8);
  auto t0 = std::chrono::steady_clock::now();
  for (long it = 0; it < iters; ++it) {
#pragma GCC unroll 12
    for (int i = 0; i < 12; ++i) a[i] = FMA(a[i], x, y);
  }
  double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  float out[$lanes], sum = 0;
  for (int i = 0; i < 12; ++i) { STORE(out, a[i]); for (int l = 0; l < $lanes; ++l) sum += out[l]; }
  double flops = double(iters) * 12 * $lanes * 2;
  std::printf("$isa float32 FMA peak of one core: %.1f GFLOP/s (%.3f s; checksum %g); at two FMA pipes that is a %.2f GHz clock\n",
              flops / s / 1e9, s, sum, flops / s / (4.0 * $lanes) / 1e9);
}
CPP
$CXX -O2 $flags "$dir/peak.cpp" -o "$dir/peak"
echo "machine: $(grep -m1 'model name' /proc/cpuinfo | sed 's/.*: //') (cpu family $(grep -m1 'cpu family' /proc/cpuinfo | sed 's/.*: //')), $(date -u '+%Y-%m-%d %H:%M') UTC"
"$dir/peak"
