// The PINN's loss: ω_p · mean R² over the PDE points + ω_d · the data term.
// Distributed, each rank sums its own points' squared errors over the global
// counts and the ranks add the terms: the full-batch loss on every rank.
#pragma once
#include <string>

#include <torch/torch.h>

#include "core/context.hpp"
#include "models/field.hpp"
#include "pde/pde.hpp"
#include "training/collocation.hpp"
#include "training/data.hpp"

namespace pirl::training {

// The data term's form, from the resolved train.data_loss: "relative"
// mean ((u − ȳ)/ȳ)²; "weighted" and "log_weighted" mean (√w·(u − ȳ))²
// (log_weighted in V space); "mse" mean (u − ȳ)².
enum class DataLossKind { mse, relative, weighted };
DataLossKind data_loss_kind(DataLoss data_loss);

// The mean of e2, or, when count > 0, its sum over count (a rank's share of
// a full-batch mean over count points).
torch::Tensor mean_over(const torch::Tensor& e2, double count);

// The data term of predictions u at the rows of d.
torch::Tensor data_term(DataLossKind kind, const torch::Tensor& u, const DataTensors& d, double count = 0.0);

// The terms of the last evaluation, on the host, and what the non-finite
// diagnostics read.
struct LossTerms {
  double loss = 0, pde = 0, data = 0;
  torch::Tensor R, u, ud;  // residuals, field values and data predictions (detached)
  int stop = 0;            // distributed: a signal seen by any rank at this evaluation (all agree)
};

class PinnLoss {
 public:
  PinnLoss(models::PinnField field, const pde::FeaturePde& pde, models::JetFunction jet, pde::ResidualScale scale,
           const DataTensors& data, DataLoss data_loss, const TrainOptions& o, const RunContext& ctx);
  // The loss at the points p (differentiable); terms() holds its parts.
  torch::Tensor operator()(const PdePoints& p);
  const LossTerms& terms() const { return last_; }

 private:
  models::PinnField field_;
  const pde::FeaturePde& pde_;
  models::JetFunction jet_;
  pde::ResidualScale scale_;
  const DataTensors& data_;
  DataLossKind kind_;
  bool log_space_;  // the data term fits V = −log φ
  const TrainOptions& o_;
  const RunContext& ctx_;
  Communicator* comm_;  // null: a single process
  double points_all_, rows_all_;  // the full-batch means' counts
  LossTerms last_;
};

}  // namespace pirl::training
