// `pirl simulate` as a library call: one Monte Carlo dataset of a config,
// interruptible and resumable bit for bit, and the sample-complexity study
// (Monte Carlo error against the number of paths).
#pragma once
#include <filesystem>
#include <functional>
#include <string>

#include "core/context.hpp"
#include "io/config.hpp"
#include "io/problem.hpp"
#include "io/run_dir.hpp"
#include "io/summary.hpp"

namespace pirl::pipeline {

struct SimulateRunOptions {
  // Rank 0's run directory (dataset.csv, metrics.json; on an interrupt
  // simulate.checkpoint and dataset.partial.csv); null on the other ranks.
  const io::RunDir* dir = nullptr;
  std::filesystem::path checkpoint;  // simulate.checkpoint of the run directory (every rank knows it)
  bool resume = false;               // continue from `checkpoint`
  std::string resume_hint;           // appended to the message of an interrupt ("resume with: ...")
  std::string command = "simulate";  // recorded in config.resolved.json
};

// Simulates cfg's dataset with cfg.simulate; writes it and its metrics on
// rank 0. Interrupted: saves the finished work and the partial statistics
// and throws Interrupted. Returns the summary (all ranks).
io::SimulateRunSummary simulate_run(const io::ExperimentConfig& cfg, const RunContext& ctx,
                                    const SimulateRunOptions& opt);

// The paper's percentage error (mean |MC − exact| / |exact| · 100 over the
// slice's grid points) and the absolute error, per mode and path count, at
// simulate.sample_complexity.t (else the first test slice). Only that
// slice's horizon is simulated. Path sets are nested: the first N paths of a
// larger run are the N-path run (same seed, same streams) when N is a
// multiple of the block.
io::SampleComplexitySummary sample_complexity(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                              const RunContext& ctx);

}  // namespace pirl::pipeline
