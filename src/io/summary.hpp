// What the pipeline's stages report: one Summary per stage and the
// RunSummary of a whole experiment. The stages (pipeline/) fill them; io
// turns them into metrics.json (to_json), report.md and plots. They hold
// what was asked, what was used, counts, timings and how the stage ended.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>

#include "reduction/reduce.hpp"
#include "reference/exact_solution.hpp"
#include "sampling/sampler.hpp"
#include "training/full_check.hpp"
#include "training/state_eval.hpp"
#include "training/train.hpp"

namespace pirl::io {

struct ReduceStageSummary {
  reduction::ReductionSummary reduction;  // the reduced model and the Assumption-1 report
  std::string features;                   // describe() of the feature map
  double wall_s = 0.0;
};

struct ReferenceStageSummary {
  reference::ReferenceSummary solver;  // method, reason, grid
  int64_t points = 0;                  // rows of reference.csv
  double wall_s = 0.0;
};

struct SimulateStageSummary {
  sampling::SamplerSummary sampler;
  double wall_s = 0.0;  // the stage's own time (the dataset written included)
};

// Errors of the Monte Carlo estimates themselves against the reference on
// the rows of one time slice (the paper's metrics).
struct McSliceError {
  double t = 0, abs_err = 0, pct_err = 0, mean_se = 0;
  int64_t points = 0;
};

// What a slice's surface plot shows: the grid points with the exact value
// and the PINN's, and the Monte Carlo rows of that time.
struct SurfaceSlice {
  double t = 0.0;
  std::vector<Eigen::VectorXd> xi;
  std::vector<double> exact, pinn;
  std::vector<Eigen::VectorXd> mc_xi;
  std::vector<double> mc;
};

struct EvaluateStageSummary {
  training::EvalSummary grid;                          // PINN against the reference on the grid
  std::vector<McSliceError> mc_slices;                 // MC data against the reference, per grid time
  std::optional<McSliceError> mc_test;                 // at the first test slice
  std::optional<training::StateEvalSummary> states;    // evaluate.states
  std::optional<training::FullCheckSummary> full_check;  // evaluate.full_check
  std::vector<SurfaceSlice> surfaces;                  // per test slice, for the plots
  double wall_s = 0.0;
};

// One experiment through every stage (pipeline::run).
struct RunSummary {
  std::string name, source, command;
  uint64_t seed = 0;
  int threads = 1;
  int n = 0, k = 0;
  bool safety = false;
  ReduceStageSummary reduce;
  ReferenceStageSummary reference;
  SimulateStageSummary simulate;
  training::TrainSummary train;
  EvaluateStageSummary evaluate;
  std::vector<std::string> plots, plot_notes;  // drawn, and why others were not
  double train_stage_s = 0.0;     // training and the model's export
  double evaluate_stage_s = 0.0;  // evaluation and plots
  double total_s = 0.0;
};

// `pirl simulate`: the sampler's summary and the command's own figures.
struct SimulateRunSummary {
  sampling::SamplerSummary sampler;
  int64_t rows = 0;
  int threads = 1;               // workers per process
  double cpu_s = 0.0;            // CPU seconds of the sampling, every rank's
  double rng_raw_normals_per_s = 0.0;  // the generator alone on one core, measured in this run (rank 0)
  double total_wall_s = 0.0;     // the command's
};

// `pirl simulate --sample-complexity`.
struct SampleComplexityPoint {
  std::string mode;  // "full" | "reduced"
  int64_t n_paths = 0;
  double pct_err = 0.0, abs_err = 0.0, wall_s = 0.0;
};
struct SampleComplexitySummary {
  double t = 0.0, horizon = 0.0;
  std::string reference;  // the exact solution's method
  std::vector<std::string> modes;
  std::vector<SampleComplexityPoint> results;
  uint64_t seed = 0;
  double wall_s = 0.0;
};

}  // namespace pirl::io
