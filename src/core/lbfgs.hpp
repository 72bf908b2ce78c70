// The project's L-BFGS: strong Wolfe line search and tolerances tight
// enough that only max_iter ends a step() call, run in chunks of
// iterations between progress lines, interrupt checks and checkpoints.
// Used by the PINN trainer, the feature polish and the decoder refit.
#pragma once
#include <cstdint>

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

}  // namespace pirl
