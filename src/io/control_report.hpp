// The records of `pirl control`: metrics.json (to_json of the
// ControlSummary), control_costs.csv (every rollout's realised cost) and the
// plots (cost_hist.png, trajectories_xi*.png, refine_error.png).
#pragma once
#include <string>

#include <nlohmann/json.hpp>

#include "io/config.hpp"
#include "io/control_summary.hpp"
#include "io/run_dir.hpp"

namespace pirl::io {

// metrics.json of a control run, under the keys docs/metrics.md documents.
nlohmann::json to_json(const ControlSummary& s);

// control_costs.csv: state, rollout, then one column per controller.
std::string control_costs_csv(const ControlSummary& s);

// The cost histogram, up to four feature trajectories of state 0 and the
// refinement's error curves of its first state, into `dir`; records what was
// drawn in s.plots and why the rest was not in s.plot_notes.
void plot_control(const RunDir& dir, const ExperimentConfig& cfg, ControlSummary& s);

}  // namespace pirl::io
