// The records of `pirl run`: metrics.json (to_json of the RunSummary), the
// PNG plots and report.md of one experiment, and the comparison of a sweep's
// points.
#pragma once
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/context.hpp"
#include "io/config.hpp"
#include "io/run_dir.hpp"
#include "io/summary.hpp"
#include "io/variants.hpp"

namespace pirl::io {

// metrics.json of one run, under the keys docs/metrics.md documents.
nlohmann::json to_json(const RunSummary& s);
nlohmann::json to_json(const McSliceError& e);

// surface_t*.png (k ≤ 2), loss.png and error_vs_t.png into `dir`; records
// what was drawn in s.plots and why the rest was not in s.plot_notes.
void plot_run(const RunDir& dir, const ExperimentConfig& cfg, const std::vector<training::HistoryRow>& history,
              RunSummary& s);

std::string run_report_md(const ExperimentConfig& cfg, const RunSummary& s);

// A sweep's comparison of its points (their metrics.json, in order):
// sweep.csv, one error-vs-value plot per numeric axis, metrics.json and
// report.md. Returns the metrics written.
nlohmann::json write_sweep(const RunDir& dir, const Experiment& ex, const std::vector<nlohmann::json>& points,
                           const RunContext& ctx, double wall_s);

}  // namespace pirl::io
