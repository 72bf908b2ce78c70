// The PDE's points: randomly shifted Halton (or uniform) collocation sets on
// the ξ box × PDE time range, one per resampling epoch, plus the data points
// as anchors, with the network-independent coefficients at all of them.
#pragma once
#include <cstdint>

#include <Eigen/Dense>
#include <torch/torch.h>

#include "pde/pde.hpp"
#include "training/data.hpp"
#include "training/train.hpp"

namespace pirl::training {

// Collocation set number `epoch`: o.collocation points on box × [t_lo, t_hi],
// a pure function of (seed, epoch) so that a resumed run redraws the same set.
void collocation_points(const Domain& dom, const TrainOptions& o, uint64_t seed, int64_t epoch, Eigen::MatrixXd& X,
                        Eigen::VectorXd& T);

// The collocation set that Adam step `step` uses (train.resample_every).
inline int64_t collocation_epoch(const TrainOptions& o, int64_t step) {
  return o.resample_every > 0 ? step / o.resample_every : 0;
}

// This rank's PDE points of one epoch: its collocation points, then (with
// train.anchors) its data points.
struct PdePoints {
  torch::Tensor X, t;       // ξ (N×k), t (N×1)
  pde::Coefficients c;      // at X
  int64_t collocation = 0;  // the first rows that are collocation points
  int64_t first = 0;        // index of the first one in the whole set
};

// The points of the current epoch, drawn again only when the epoch changes.
class CollocationSchedule {
 public:
  CollocationSchedule(const Domain& dom, const TrainOptions& o, uint64_t seed, const pde::FeaturePde& pde,
                      const DataTensors& data, const torch::TensorOptions& dt, const Shard& shard, bool sharded);
  const PdePoints& at(int64_t epoch);
  const PdePoints& current() const { return points_; }

 private:
  const Domain& dom_;
  const TrainOptions& o_;
  uint64_t seed_;
  const pde::FeaturePde& pde_;
  const DataTensors& data_;
  pde::Coefficients anchor_;  // coefficients at the data points
  torch::TensorOptions dt_;
  Shard shard_;
  bool sharded_;
  int64_t epoch_ = -1;
  PdePoints points_;
};

}  // namespace pirl::training
