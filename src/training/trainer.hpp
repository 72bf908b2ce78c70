// The PINN trainer: training::train is PinnTrainer(...).run(). Its parts
// live apart and can be tested alone: the data and its weights
// (training/data.hpp), the collocation sets (training/collocation.hpp), the
// loss (training/loss.hpp) and the checkpoints (training/checkpoint.hpp);
// this type is the optimiser loop around them: Adam, then L-BFGS on the last
// collocation set, with logging, history, interrupts and the numerical guards.
#pragma once
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <torch/torch.h>

#include "core/progress.hpp"
#include "core/timer.hpp"
#include "pde/pde.hpp"
#include "training/checkpoint.hpp"
#include "training/collocation.hpp"
#include "training/data.hpp"
#include "training/fused_adam.hpp"
#include "training/loss.hpp"
#include "training/train.hpp"

namespace pirl::training {

// Adam's learning rate at `step` (train.lr_schedule: lr -> lr_final).
double learning_rate(const TrainOptions& o, int64_t step);

class PinnTrainer {
 public:
  // Validates the inputs (InputError) and builds the field, the data and the loss.
  PinnTrainer(const Domain& dom, const sampling::Dataset& data, const TrainOptions& o, const RunContext& ctx,
              const TrainControl& control);
  PinnTrainer(const PinnTrainer&) = delete;
  PinnTrainer& operator=(const PinnTrainer&) = delete;

  // Trains (resuming from control.dir when asked); call once.
  TrainResult run();

 private:
  void check_inputs() const;
  void build_field();
  void build_data();
  void resume();
  void adam_phase();
  void lbfgs_phase();
  void finish();

  // Bookkeeping of one step.
  void record(int phase, double lr);
  void show(double lr);
  void save_checkpoint();
  void interrupt_now(const char* phase);
  bool stop_now() const { return control_.stop_after >= 0 && step_ >= control_.stop_after; }
  void sync_gradients();

  // The numerical guards (trainer_guards.cpp): RuntimeFailure naming where
  // a non-finite loss, gradient or parameter comes from.
  void check_finite(const char* phase) const;
  void check_gradients(const char* phase) const;
  void check_parameters(int64_t chunk_end) const;
  std::string diagnose(const char* phase) const;
  std::string point_of(int64_t i) const;
  std::string last_good() const;

  const Domain& dom_;
  const sampling::Dataset& data_;
  const TrainOptions& o_;
  const RunContext& ctx_;
  const TrainControl& control_;
  Stopwatch clock_;
  TrainResult res_;
  TrainSummary& sum_ = res_.summary;
  torch::Dtype dtype_ = torch::kFloat32;
  torch::TensorOptions dt_;          // every tensor of the run: its dtype on its device
  Communicator* comm_;               // null: a single process
  models::JetFunction jet_;
  std::optional<pde::FeaturePde> pde_;
  DataRows rows_;                    // the selected rows on the host
  DataTensors tensors_;              // this rank's share of them
  std::optional<CollocationSchedule> points_;
  std::optional<PinnLoss> loss_;
  std::unique_ptr<FusedAdam> adam_;
  std::unique_ptr<torch::optim::LBFGS> lbfgs_;
  TrainCheckpoint checkpoint_;
  std::optional<Progress> progress_;
  int64_t total_ = 0, step_ = 0, start_step_ = 0, saved_step_ = -1;
};

}  // namespace pirl::training
