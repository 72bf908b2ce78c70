// What `pirl features` reports (pipeline::learn_features): every restart of
// the autoencoder, the kept one's held-out measures (representation,
// reconstruction, Assumption-1 spread by the reduce machinery), its decoder
// refit, and the pipeline run on the learned and the analytic features.
// io/features_report.hpp turns it into metrics.json, report.md, the csv files
// and the plots.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>

#include "features/learn.hpp"
#include "features/options.hpp"
#include "io/control_summary.hpp"
#include "io/summary.hpp"
#include "io/variants.hpp"
#include "reduction/reduce.hpp"

namespace pirl::io {

// One restart's training, measured on the held-out states.
struct FeaturesRestart {
  uint64_t seed = 0;
  features::FeaturesTrainResult res;
  Eigen::MatrixXd L;     // ξ̂ of the held-out states
  Eigen::VectorXd rhat;  // the decoder's reconstruction of their costs
  features::Representation rep;
  double rec = 0.0;     // reconstruction error %
  double spread = 0.0;  // Assumption-1 spread (inf: the reduce check failed)
  reduction::ReductionSummary red;
  features::RefitSummary refit;
  std::string reduce_error;  // why the reduce check failed, if it did
  double eval_s = 0.0;
};

// A restart's row in metrics.json's restarts[] (the kept one's full record is
// FeaturesSummary::best).
struct FeaturesRestartRow {
  uint64_t seed = 0;
  double spread = 0.0, rec = 0.0, rep_pct = 0.0, train_s = 0.0;
  std::string reduce_error;
  std::optional<double> rec_after_refit;  // the kept restart's, after the decoder refit
};

// One side of the closed loop (autoencoder.pipeline): `pirl run` on a config.
struct FeaturesPipelineRun {
  std::string name;    // "learned" | "analytic"
  std::string config;  // pipeline_<name>.json, the config it ran (in the run directory)
  RunSummary run;
  // With a control section: `pirl control` of that config with the run's
  // model.pt, in pipeline_<name>/control/ (both pay the analytic cost).
  std::optional<ControlSummary> control;
};

struct FeaturesLoopSummary {
  // The decoder (the learned pipeline's cost) at uniform points of the box of
  // the learned features, against the training costs' range.
  double decoder_min = 0.0, decoder_max = 0.0, train_cost_min = 0.0, train_cost_max = 0.0;
  bool leaves_cost_range = false;
  std::string warning;  // when it does
  std::vector<FeaturesPipelineRun> runs;  // learned, then analytic
  double test_t = 0.0;                    // the state evaluation's slice
  double wall_s = 0.0;
};

struct FeaturesSummary {
  std::string name;
  features::FeaturesOptions options;  // the config's autoencoder section
  int n = 0;
  int64_t n_train = 0, n_test = 0;
  std::string system, analytic_features;  // describe() of the SDE and of the analytic features
  // The held-out states (the first rows are features.csv's): x, ξ(x), c(x).
  Eigen::MatrixXd test, xi_test;
  Eigen::VectorXd c_test;
  std::vector<FeaturesRestartRow> restarts;
  int64_t kept = 0;  // 0-based index of the kept restart
  FeaturesRestart best;
  double tolerance = 0.0;  // of the Assumption-1 check
  std::string jet_isa;     // the jet kernels' rounding (PIRL_JET_ISA)
  double train_s = 0.0;    // every restart's training
  double eval_s = 0.0;     // every restart's evaluation, and the refit
  std::optional<FeaturesLoopSummary> loop;
  double wall_s = 0.0;
};

// A point of a features sweep: its labels and its run's metrics.json.
struct FeaturesSweepPoint {
  std::string label, slug;
  Assignment assignment, with;
  nlohmann::json metrics;
  bool kept = false;  // finished by an earlier invocation (--resume)
};

}  // namespace pirl::io
