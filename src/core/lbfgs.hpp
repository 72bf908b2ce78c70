// The project's L-BFGS: strong Wolfe line search and tolerances tight
// enough that only max_iter ends a step() call, run in chunks of
// iterations between progress lines, interrupt checks and checkpoints.
// Used by the PINN trainer, the feature polish and the decoder refit.
#pragma once
#include <algorithm>
#include <cstdint>
#include <limits>
#include <memory>
#include <type_traits>
#include <vector>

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

struct LbfgsRun {
  int64_t iterations = 0;  // run; fewer than asked once converged
  int64_t restarts = 0;    // fresh optimisers after a stalled chunk
};

// Up to `iterations` L-BFGS iterations (strong_wolfe_lbfgs) on `params`, in
// chunks of at most `chunk`, with LbfgsStall's restarts and early end.
// `loss()` evaluates the loss, backpropagates it and returns it (the
// gradients are zeroed before each call); `after(done, chunk_start_loss)`
// runs after every chunk (progress lines, interrupt checks, history). An
// `after` that returns bool may move the parameters itself (the feature
// polish fits its decoder alone between chunks): returning true says it did,
// and the next chunk starts a fresh optimiser, because torch's L-BFGS would
// pair its last step with a gradient taken elsewhere and corrupt its
// curvature history. Such a move counts as progress for the stall guard.
template <class Loss, class After>
LbfgsRun run_lbfgs(const std::vector<torch::Tensor>& params, int64_t iterations, int64_t chunk, Loss&& loss,
                   After&& after) {
  auto make = [&] { return std::make_unique<torch::optim::LBFGS>(params, strong_wolfe_lbfgs()); };
  auto opt = make();
  LbfgsStall stall;
  LbfgsRun run;
  while (run.iterations < iterations) {
    const int64_t iters = std::min(chunk, iterations - run.iterations);
    set_lbfgs_chunk(*opt, iters);
    const double start = opt->step([&]() -> torch::Tensor {
                               opt->zero_grad();
                               return loss();
                             })
                             .template item<double>();
    run.iterations += iters;
    bool moved = false;
    if constexpr (std::is_same_v<decltype(after(run.iterations, start)), bool>)
      moved = after(run.iterations, start);
    else
      after(run.iterations, start);
    if (moved) {
      opt = make();
      run.restarts += stall.restarts();
      stall = LbfgsStall();  // the next chunk starts from the moved parameters' loss
      continue;
    }
    const auto v = stall.next(start);
    if (v == LbfgsStall::Verdict::converged) break;
    if (v == LbfgsStall::Verdict::restart) opt = make();
  }
  run.restarts += stall.restarts();
  return run;
}

}  // namespace pirl
