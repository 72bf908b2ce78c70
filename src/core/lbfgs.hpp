// The project's L-BFGS: strong Wolfe line search and tolerances tight
// enough that only max_iter ends a step() call, run in chunks of
// iterations between progress lines, interrupt checks and checkpoints.
// Used by the PINN trainer, the feature polish and the decoder refit.
#pragma once
#include <cstdint>
#include <limits>

#include <torch/torch.h>

namespace pirl {

inline torch::optim::LBFGSOptions strong_wolfe_lbfgs(int64_t history = 50) {
  return torch::optim::LBFGSOptions(1.0)
      .history_size(history)
      .tolerance_grad(1e-12)
      .tolerance_change(1e-15)
      .line_search_fn("strong_wolfe");
}

// The next step() call runs at most `iters` iterations.
inline void set_lbfgs_chunk(torch::optim::LBFGS& opt, int64_t iters) {
  static_cast<torch::optim::LBFGSOptions&>(opt.param_groups()[0].options()).max_iter(iters);
}

// Progress of a chunked L-BFGS run. Once a line search finds no decrease
// (a float32 loss near its rounding floor), torch's L-BFGS stops every later
// step() call at once from the same state: the run is stuck for good. Fed
// with each chunk's starting loss (what step() returns), it says when the
// chunk before made no progress: the caller then drops the history (a fresh
// optimiser, whose first step is steepest descent) or, when that happened
// right after a fresh start, ends the run as converged.
class LbfgsStall {
 public:
  enum class Verdict { progress, restart, converged };
  Verdict next(double chunk_start_loss) {
    const bool stalled = chunk_start_loss >= last_;
    last_ = chunk_start_loss;
    if (!stalled) {
      fresh_ = false;
      return Verdict::progress;
    }
    if (fresh_) return Verdict::converged;
    fresh_ = true;
    ++restarts_;
    return Verdict::restart;
  }
  int64_t restarts() const { return restarts_; }

 private:
  double last_ = std::numeric_limits<double>::infinity();
  bool fresh_ = false;
  int64_t restarts_ = 0;
};

}  // namespace pirl
