// The records of `pirl simulate`: metrics.json of a dataset's run, and the
// sample-complexity study's csv, plot and metrics.
#pragma once
#include <string>

#include <nlohmann/json.hpp>

#include "io/config.hpp"
#include "io/run_dir.hpp"
#include "io/summary.hpp"

namespace pirl::io {

nlohmann::json to_json(const SimulateRunSummary& s);

// sample_complexity.csv, sample_complexity.png and metrics.json into `dir`;
// returns whether the plot was drawn (`why` says why not).
bool write_sample_complexity(const RunDir& dir, const ExperimentConfig& cfg, const SampleComplexitySummary& s,
                             std::string* why);

}  // namespace pirl::io
