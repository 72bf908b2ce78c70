// Options of the PINN trainer (`train` section of a config).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace pirl::training {

struct TrainOptions {
  std::vector<int64_t> hidden = {32, 32, 32};  // hidden layer widths
  std::string activation = "tanh";
  int64_t adam_steps = 5000;
  double lr = 1e-3;
  std::string derivatives = "autograd";  // "autograd" | "jet": how input derivatives are computed
};

}  // namespace pirl::training
