// The trainer's checkpoints: the field, both optimisers' states, the step
// and the loss history, in one core/checkpoint.hpp file of kind "train"
// (checkpoint.pt, the one before it kept as checkpoint.prev.pt) tied to the
// run's seed, so that a resumed run continues bit for bit where the
// interrupted one stopped.
#pragma once
#include <cstdint>
#include <filesystem>
#include <ostream>
#include <vector>

#include <torch/torch.h>

#include "models/field.hpp"
#include "training/fused_adam.hpp"
#include "training/train.hpp"

namespace pirl::training {

// The loss history as a float64 tensor (one row per HistoryRow) and back.
torch::Tensor history_tensor(const std::vector<HistoryRow>& h);
std::vector<HistoryRow> history_from(const torch::Tensor& t);

class TrainCheckpoint {
 public:
  // dir empty: no checkpoints (save does nothing, load refuses).
  explicit TrainCheckpoint(const std::filesystem::path& dir);
  bool enabled() const { return !path_.empty(); }
  const std::filesystem::path& path() const { return path_; }

  // Writes the state at `step`; `dt` makes the placeholders of L-BFGS's
  // unpicklable scratch tensors.
  void save(models::PinnField& field, FusedAdam& adam, torch::optim::LBFGS& lbfgs, int64_t step,
            const std::vector<HistoryRow>& history, uint64_t seed, const torch::TensorOptions& dt) const;

  // Loads the latest checkpoint, or the previous one when the latest is
  // damaged or does not fit this configuration (a note on `log` then), into
  // field and optimisers; returns the step and sets `history`. InputError
  // (core/checkpoint.hpp's refusals) when neither loads, or when the run's
  // seed is not the checkpoint's.
  int64_t load(models::PinnField& field, FusedAdam& adam, torch::optim::LBFGS& lbfgs,
               std::vector<HistoryRow>& history, uint64_t seed, std::ostream& log) const;

 private:
  std::filesystem::path path_;
};

}  // namespace pirl::training
