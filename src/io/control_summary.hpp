// What `pirl control` reports (pipeline::control): the value model it used,
// the closed loop of each controller, and the importance-sampling refinement.
// io/control_report.hpp turns it into metrics.json, control_costs.csv and the
// plots.
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "control/closed_loop.hpp"
#include "control/refine.hpp"
#include "core/enum_names.hpp"
#include "sampling/sampler.hpp"
#include "training/train.hpp"

namespace pirl::io {

// Where the value model came from: not needed, trained here, or a file.
enum class ModelSource { none, train, file };
constexpr std::array<EnumName<ModelSource>, 3> enum_names(ModelSource) {
  return {{{ModelSource::none, "none"}, {ModelSource::train, "train"}, {ModelSource::file, "file"}}};
}

// The value function behind the PINN controller and the refinement's guide.
struct ControlModelSummary {
  ModelSource source = ModelSource::none;
  std::string path;               // the model.pt the controller loaded
  std::string describe;           // "file": the model's own description
  std::optional<bool> log_space;  // whether the model predicts log φ (absent: no model)
  // "train": the Monte Carlo data and the PINN trained on it.
  sampling::SamplerSummary sampler;
  double simulate_s = 0.0;
  training::TrainSummary train;
  std::optional<training::EvalSummary> eval;  // against the exact reference, when Riccati applies
  double wall_s = 0.0;                        // simulation, training and export
};

// One initial state of the closed loop.
struct ControlState {
  Eigen::VectorXd features;             // p(x0)
  std::optional<double> riccati_value;  // V(x0, t0) of the exact LQ controller, when there is one
};

// The refinement at one initial state (control.refine.states).
struct ControlRefineState {
  int64_t state = 0;  // index into the initial states
  control::RefineResult result;
};

struct ControlSummary {
  std::string name;
  int n = 0, k = 0;
  int64_t rollouts = 0;  // per initial state (control.rollouts)
  int64_t block = 0;     // control.block
  ControlModelSummary model;
  control::ClosedLoopResult closed_loop;  // per controller, in control.controllers order
  std::vector<ControlState> states;       // the initial states (control.initial_states, then the lifted features)
  std::vector<std::string> notes;         // controllers left out, warnings
  // Whose features and cost the closed loops pay and the exact controller
  // solves: "config", or "evaluate.truth" (the system's own, when the
  // config's features are learned).
  std::string costs = "config";
  bool refine_ran = false;
  std::vector<ControlRefineState> refine;
  std::optional<std::string> refine_skipped;  // control.refine.enabled but impossible: why
  std::vector<std::string> plots, plot_notes;  // drawn, and why others were not
  std::string machine;
  double wall_s = 0.0;
};

}  // namespace pirl::io
