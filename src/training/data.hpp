// The trainer's data: the resolved loss choices, the training rows as
// tensors of the run's dtype, their weights, and each rank's share of them.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "sampling/dataset.hpp"
#include "training/train.hpp"

namespace pirl::training {

// The "auto" choices of TrainOptions resolved for one problem.
models::OutputTransform resolve_output(const Domain& dom, const TrainOptions& o);
pde::ResidualScale resolve_residual(const Domain& dom, const TrainOptions& o);
DataLoss resolve_data_loss(const Domain& dom, const TrainOptions& o);

// [lo, hi] of the PDE's time domain: train.pde_t, else the data grid's.
std::pair<double, double> pde_time_range(const Domain& dom, const TrainOptions& o);

// Data parallelism: rank r of N keeps the contiguous slice [n·r/N, n·(r+1)/N)
// of the data rows and of each collocation set.
struct Shard {
  int64_t lo = 0, n = 0;
};
Shard shard_of(int64_t n, int64_t rank, int64_t world);

// Host data to a tensor of the run's dtype on the run's device.
torch::Tensor to_tensor(const Eigen::MatrixXd& m, const torch::TensorOptions& to);
torch::Tensor to_tensor(const std::vector<double>& v, const torch::TensorOptions& to);

// Rejects selected rows the data loss cannot fit (φ̄ <= 0 for "relative" or
// value_exp, a non-finite V̄ for "log_weighted"), naming the row.
void check_data_rows(const sampling::Dataset& data, const DataSelection& sel, DataLoss data_loss,
                     models::OutputTransform output);

// The targets and weights of the selected rows, on the host. φ space:
// ȳ = φ̄ with w = 1/(SE² + (1e-3·|φ̄|)²); V space ("log_weighted"): ȳ = V̄ =
// −log φ̄ with w = 1/(SE_V² + 1e-6) (the floor 1e-3 in V is the relative
// floor 1e-3 in φ).
struct DataRows {
  Eigen::MatrixXd X;           // ξ, one row per training row
  std::vector<double> t, y, w;
};
DataRows data_rows(const sampling::Dataset& data, const DataSelection& sel, int k, bool log_space);

// √(w·κ) with κ = median (s²/ȳ²) (φ space) or median s² (V space), s² = 1/w:
// the data loss at the noise level is then the typical squared relative
// error, as for "relative" (normalising by the mean weight instead would
// hand all weight to the noise-free rows, e.g. the terminal slice). The
// loss uses √w·(u − ȳ): w itself reaches 1e50 for ȳ ~ 1e-25 (the paper
// text's costs) and would overflow float32.
std::vector<double> scaled_sqrt_weights(const std::vector<double>& w, const std::vector<double>& y, bool log_space);

// A float32 "weighted" loss cannot represent targets below 1e-30 or weights
// above 1e30: InputError naming the first such row and the ways out.
void check_float32_weighted(const sampling::Dataset& data, const DataSelection& sel, const DataRows& rows,
                            const std::vector<double>& sqrt_w);

// This rank's training rows as tensors of the run's dtype and device.
struct DataTensors {
  torch::Tensor X, t, y, sw, inv_y;  // ξ (n×k), t, ȳ, √w, 1/ȳ (n×1 each)
  Shard shard;                       // the rows of the selection they are
  int64_t n_all = 0;                 // rows over all ranks
};
DataTensors data_tensors(const DataRows& rows, const std::vector<double>& sqrt_w, const torch::TensorOptions& dt,
                         const Shard& shard, bool sharded);

}  // namespace pirl::training
