// Adam with one fused pass per parameter tensor.
//
// torch::optim::Adam updates each parameter with about ten separate tensor
// ops (moments, bias corrections, square root, divide, update), each a full
// dispatch through ATen. For the PINN's small networks (eight tensors, ~2,300
// numbers) those dispatches, not the arithmetic, are the optimiser's cost
// (docs/performance.md breaks a step down). FusedAdam does the same update
// in one loop per tensor over raw memory.
//
// It is a drop-in torch::optim::Adam: the same options, the same per-parameter
// state (AdamParamState, so checkpoints written by either load into either),
// the same arithmetic in the same order (float64 results agree with Adam's to
// rounding; tests/training/fused_adam_test.cpp). Parameters it cannot fuse
// (not on the CPU, not float32/float64, not contiguous, sparse gradients, or
// amsgrad) take Adam's own step, so it is never less general than Adam.
#pragma once
#include <vector>

#include <torch/torch.h>

namespace pirl::training {

class FusedAdam : public torch::optim::Adam {
 public:
  explicit FusedAdam(std::vector<torch::Tensor> params, torch::optim::AdamOptions options = {})
      : torch::optim::Adam(std::move(params), options) {}

  torch::Tensor step(LossClosure closure = nullptr) override;

  // Whether the last step() took the fused loop for every parameter (false
  // when any parameter fell back to Adam's own step). For tests and benches.
  bool last_step_fused() const { return last_fused_; }

 private:
  bool last_fused_ = false;
};

}  // namespace pirl::training
