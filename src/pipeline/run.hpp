// pipeline::run: one experiment through every stage, in memory.
//
//   reduce -> exact reference -> Monte Carlo data -> PINN training ->
//   evaluation (PINN and MC against the reference) -> plots -> report.md
//
// With a run directory, each stage leaves its record there as it ends
// (reduced_model.json, reference.csv, dataset.csv, model.pt, the training's
// checkpoints and loss history), and the run ends with metrics.json
// (io::to_json of the summary), the plots and report.md. A sweep runs one
// experiment per point in <dir>/<point>/ and compares them.
#pragma once
#include <filesystem>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "core/context.hpp"
#include "io/run_dir.hpp"
#include "io/summary.hpp"
#include "io/variants.hpp"

namespace pirl::pipeline {

struct RunOptions {
  const io::RunDir* dir = nullptr;  // where the records go; null: nothing is written
  std::string command = "run";      // recorded in config.resolved.json
  // An interrupted training: what to add to the message (how to resume),
  // given the config and the run directory. Empty: nothing.
  std::function<std::string(const io::ExperimentConfig&, const std::filesystem::path&)> resume_hint;
  // Called when a run (or a sweep point) has written its metrics.json.
  std::function<void(const io::ExperimentConfig&, const nlohmann::json& metrics, const std::filesystem::path& dir)>
      on_done;
};

// One experiment (a config without a sweep).
io::RunSummary run(const io::ExperimentConfig& cfg, const RunContext& ctx, const RunOptions& opt = {});

// An experiment: its one config, or every point of its sweep (each in
// <dir>/<point>/, all with the same seed), then the sweep's comparison.
// Returns the metrics.json written at the top (the run's, or the sweep's).
nlohmann::json run(const io::Experiment& ex, const RunContext& ctx, const RunOptions& opt = {});

}  // namespace pirl::pipeline
