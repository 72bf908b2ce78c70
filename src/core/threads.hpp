// The number of threads LibTorch's kernels compute with, including the BLAS
// under them.
//
// at::set_num_threads sets LibTorch's intra-op pool only. Debian's LibTorch
// calls the system BLAS, which with libopenblas0-pthread keeps a pool of its
// own, sized to the machine (2 threads here), whatever LibTorch was told. Every
// sgemm of an autograd step then wakes a second thread that spins in
// sched_yield between calls: on this 2-core machine that took ~19 % of the
// process's CPU time in a `pirl bench` profile, made the "1 thread" autograd
// step 5.0-6.4 ms instead of 4.2-4.5 ms, and took the second core from
// sampler workers. set_compute_threads sets both pools. OpenBLAS's setter is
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
