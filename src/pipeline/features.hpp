// `pirl features` as a library call: learns features ξ̂ = p_θ(x) with the
// autoencoder-like network (features/learn.hpp), once per restart, keeps the
// restart with the smallest Assumption-1 spread (the reduce machinery's check
// of the exported encoder on held-out states), refits its decoder, exports
// it as TorchScript (encoder.pt, usable as features.type = "torchscript")
// and measures it against the config's analytic features. With
// autoencoder.pipeline it then runs the pipeline (pipeline::run) on the
// learned and on the analytic features and compares them at the same states.
#pragma once
#include <filesystem>
#include <functional>
#include <set>
#include <string>

#include "core/context.hpp"
#include "io/config.hpp"
#include "io/features_summary.hpp"
#include "io/run_dir.hpp"
#include "io/variants.hpp"
#include "pipeline/run.hpp"

namespace pirl::pipeline {

struct FeaturesRunOptions {
  bool resume = false;               // continue from the checkpoints in the run directory
  std::string command = "features";  // recorded in config.resolved.json
  std::string resume_hint;           // the command line that resumes (appended to an interrupt's message)
  bool quiet = false;                // no headings of the sweep's points and the closing loop's runs
  // The closing loop's runs: a check of a run config before it starts (e.g.
  // its memory), and the pipeline options of a run into a directory.
  std::function<void(const io::ExperimentConfig&)> check_resources;
  std::function<RunOptions(const io::RunDir&)> run_options;
};

// Whether `dir` holds a checkpoint that a resume can continue from.
bool has_features_checkpoint(const features::FeaturesOptions& o, const std::filesystem::path& dir);

// One feature-learning run of a validated config into `dir`: encoder.pt,
// metrics.json (io::to_json of the summary), report.md and the rest
// (io/features_report.hpp).
io::FeaturesSummary learn_features(const io::ExperimentConfig& cfg, const io::RunDir& dir, const RunContext& ctx,
                                   const FeaturesRunOptions& opt);

struct FeaturesSweepSummary {
  size_t ran = 0;         // points run or kept by this invocation
  int kept = 0;           // points an earlier invocation finished (--resume)
  bool compared = false;  // sweep.csv, metrics.json and report.md written (every point was selected)
  double wall_s = 0.0;    // this invocation's
};

// A sweep (the paper's architecture tables: autoencoder.encoder over widths):
// one run per point in dir/<point>/, the same seed for each, then sweep.csv,
// metrics.json (points[*]) and report.md comparing them. `only` (0-based)
// runs those points and writes no comparison; a resume keeps the finished
// points, continues an interrupted one from its checkpoint and runs the rest,
// so points run in parallel processes are gathered by one last resume.
FeaturesSweepSummary learn_features_sweep(const io::Experiment& ex, const io::RunDir& dir, const RunContext& ctx,
                                          const FeaturesRunOptions& opt, const std::set<size_t>& only = {});

}  // namespace pirl::pipeline
