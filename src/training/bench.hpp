// The PINN training step, timed by the autograd jet and by the fused jet side
// by side in one process (`pirl bench`).
//
// A step is what the trainer does: the jet on all `points` (collocation
// points and, as with train.anchors, the trainer's default, the
// `data_points` data points among them), the value-PDE residual
// r u - u_t - sum drift_i u_i - 1/2 sum alpha_i u_ii on all of them, a data
// MSE term on the jet's values at the data points, loss.backward() and an
// Adam step (training::FusedAdam, the trainer's optimiser). Both paths take
// the same step; only the jet differs. second_order picks the jet's mode
// (models/pinn.hpp):
//   generator (the default, the trainer's way): the whole operator
//       u_t + sum drift_i u_i + 1/2 sum alpha_i u_ii as one stream of the
//       fused jet, with no first-order stream along t (4 streams for k = 2);
//   weighted: alpha as per-point weights, one second-order stream, the
//       first derivatives along every input (5 streams);
//   diagonal: the k diagonal second derivatives, weighted afterwards (6).
// Autograd forms the same sums from its full gradient and diagonal.
#pragma once
#include <cstdint>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include "core/choices.hpp"
#include "models/choices.hpp"

namespace pirl::training {

struct BenchCase {
  std::string name;
  int64_t points = 1100;      // points of the jet and the residual (data points included)
  int64_t data_points = 100;  // of `points`, those with a data term (anchors)
  int64_t k = 2;              // features; the network has k + 1 inputs
  std::vector<int64_t> hidden = {32, 32, 32};
  Activation activation = Activation::tanh;
  FloatType dtype = FloatType::float32;
  int64_t steps = 100;                     // timed steps per repeat and path
  models::JetMode second_order = models::JetMode::generator;
};

struct BenchResult {
  BenchCase bench;
  double autograd_ms = 0, jet_ms = 0;          // median ms/step over the repeats
  double autograd_ms_min = 0, jet_ms_min = 0;
  std::vector<double> autograd_ms_repeats, jet_ms_repeats;
  double flops_per_step = 0;                   // the jet's analytic count (models::jet_flops)
  double first_loss_rel_diff = 0;              // of the two paths' first steps: they compute the same step
  double speedup() const { return autograd_ms / jet_ms; }
  double autograd_gflops() const { return flops_per_step / (autograd_ms * 1e6); }
  double jet_gflops() const { return flops_per_step / (jet_ms * 1e6); }
};

struct BenchSummary {
  std::string machine, isa, device;
  int threads = 1;       // LibTorch's intra-op threads
  int blas_threads = -1;  // -1: not OpenBLAS
  int64_t repeats = 0;
  std::vector<BenchResult> cases;
};

struct BenchOptions {
  std::string name = "pinn_step";
  int threads = 1;             // intra-op threads of LibTorch (and of OpenBLAS)
  int64_t repeats = 5;         // alternating timed rounds per case
  int64_t warmup_steps = 10;
  std::string device = "cpu";  // validated by the reader
  std::vector<BenchCase> cases;
  uint64_t seed = 1;           // both paths start from the same network and data
  std::ostream* log = &std::cerr;  // notices of the jet's resolution
  // Called once the threads are set, before the first case; and after each
  // case (the summary so far, whose last case is the new one).
  std::function<void(const BenchSummary&)> on_start, on_case;
};

BenchSummary run_bench(const BenchOptions& opt);

}  // namespace pirl::training
