// `pirl control` as a library call: the closed loop of the controller
// u = −σᵀ∇ₓV̂ from a learned value function, against the exact LQ controller
// and zero control, on the full n-dimensional SDE with common random
// numbers; then the importance-sampling refinement of u* at chosen states
// against the naive path-integral estimate.
#pragma once
#include <functional>
#include <string>

#include "core/context.hpp"
#include "io/config.hpp"
#include "io/control_summary.hpp"
#include "io/run_dir.hpp"

namespace pirl::pipeline {

struct ControlRunOptions {
  // The value model: the path of a TorchScript model.pt, or empty ("train"):
  // run the Monte Carlo and PINN stages on the config's grid (model.pt lands
  // in the run directory and the controller uses that exported file).
  std::string model_file;
  std::string model_key = "control.model";  // what to name in a message about `model` (e.g. "--model")
  // Creates the run directory; called once the inputs (the model file
  // included) are known to be usable, so that a bad input leaves none.
  std::function<io::RunDir()> open_dir;
  std::string command = "control";  // recorded in config.resolved.json
};

// The checks of the inputs that need no work: a value problem, initial states.
void check_control_config(const io::ExperimentConfig& cfg);

// Runs the control study of cfg; writes config.resolved.json, model.pt (when
// trained), metrics.json (io::to_json of the summary), control_costs.csv and
// the plots into the run directory.
io::ControlSummary control(const io::ExperimentConfig& cfg, const RunContext& ctx, const ControlRunOptions& opt);

}  // namespace pirl::pipeline
