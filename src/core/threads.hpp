// The number of threads LibTorch's kernels compute with, including the BLAS
// under them.
//
// at::set_num_threads sets LibTorch's intra-op pool only. Debian's LibTorch
// calls the system BLAS, which with libopenblas0-pthread keeps a pool of its
// own, sized to the machine whatever LibTorch was told; its threads then spin
// between the small sgemms of a training step, slowing the "1 thread" step and
// taking cores from sampler workers (docs/performance.md). set_compute_threads
// sets both pools. OpenBLAS's setter is
// looked up at run time, so a netlib (or other) BLAS needs nothing.
//
// Header-only and LibTorch-dependent: include it only from libraries that
// link LibTorch (core itself does not).
#pragma once
#include <dlfcn.h>

#include <ATen/Parallel.h>

namespace pirl {

// OpenBLAS's thread count, or -1 when the BLAS in this process is not OpenBLAS.
inline int blas_threads() {
  using Get = int (*)();
  auto get = reinterpret_cast<Get>(dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
  return get ? get() : -1;
}

inline void set_compute_threads(int n) {
  at::set_num_threads(n);
  using Set = void (*)(int);
  if (auto set = reinterpret_cast<Set>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) set(n);
}

}  // namespace pirl
