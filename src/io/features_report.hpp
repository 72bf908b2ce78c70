// The records of `pirl features`: metrics.json (to_json of the
// FeaturesSummary), report.md, reduced_model.json, loss_history.csv,
// features.csv and the plots (features_scatter.png, reconstruction.png,
// loss.png); and a features sweep's sweep.csv, metrics.json and report.md.
#pragma once
#include <array>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "io/features_summary.hpp"
#include "io/run_dir.hpp"
#include "io/variants.hpp"

namespace pirl::io {

// metrics.json of a feature-learning run, under the keys docs/metrics.md documents.
nlohmann::json to_json(const FeaturesSummary& s);

// loss_history.csv: step, total loss, L_RC, L_CT.
std::string loss_history_csv(const std::vector<std::array<double, 4>>& history);

// Everything but metrics.json: reduced_model.json, loss_history.csv,
// features.csv (a sample of the held-out states), the plots and report.md.
void write_features_records(const RunDir& dir, const FeaturesSummary& s);

// A sweep's comparison of its points (in order): sweep.csv, metrics.json and
// report.md. Returns the metrics written.
nlohmann::json write_features_sweep(const RunDir& dir, const Experiment& ex,
                                    const std::vector<FeaturesSweepPoint>& points, uint64_t seed,
                                    double invocation_wall_s);

}  // namespace pirl::io
