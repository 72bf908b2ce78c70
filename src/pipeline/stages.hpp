// The stages of an experiment, each a function of a validated config (its
// Options), the stage inputs and a run context, returning the stage's output
// and its Summary (io/summary.hpp). The commands call one stage or all of
// them (pipeline/run.hpp); what is shared between them (the PDE domain of a
// config, the reduced/full-dimensional dispatch of the samplers) exists only
// here.
#pragma once
#include <memory>
#include <vector>

#include "core/context.hpp"
#include "io/config.hpp"
#include "io/problem.hpp"
#include "io/summary.hpp"
#include "reference/exact_solution.hpp"
#include "sampling/sampler.hpp"
#include "training/train.hpp"

namespace pirl::pipeline {

// 1. Reduce: the system, the feature map, the feature-space cost and the
// comparison-theorem reduction on the config's feature grid.
io::Problem reduce(const io::ExperimentConfig& cfg, const RunContext& ctx, io::ReduceStageSummary* summary = nullptr);

// 2. Reference: the exact solution of the reduced model on the config's grid
// box, with finite-difference snapshots kept at `times` (the grid's, when
// empty).
std::unique_ptr<reference::ExactSolution> reference(const io::ExperimentConfig& cfg, const reduction::ReducedModel& model,
                                                    const std::vector<double>& times = {});

// 3. Simulate: Monte Carlo data at the config's grid points (or, in the full
// dimension, at opt.states when given), reduced or full-dimensional as
// opt.mode says. Grid points outside the feature map's range are an input
// error naming grid.xi.
sampling::Dataset simulate(const io::ExperimentConfig& cfg, const io::Problem& problem,
                           const sampling::SimulateOptions& opt, const RunContext& ctx,
                           sampling::SamplerSummary* summary = nullptr, const sampling::SamplerControl& control = {});

// Noise-free data: the reference's values at every grid point and time
// (`pirl train --data exact`).
sampling::Dataset exact_dataset(const io::ExperimentConfig& cfg, const reference::ExactSolution& exact);

// The PINN's PDE problem: the reduced model on the config's grid box and
// times, with the evaluation slices.
training::Domain domain(const io::ExperimentConfig& cfg, const reduction::ReducedModel& model);

// 4. Train: the PINN on `data` plus the PDE residual (training::train).
training::TrainResult train(const io::ExperimentConfig& cfg, const reduction::ReducedModel& model,
                            const sampling::Dataset& data, const RunContext& ctx,
                            const training::TrainControl& control = {});

// 5. Evaluate: the PINN and the Monte Carlo data against the reference on the
// grid, at states of the full system when evaluate.states asks, and the
// surfaces of the test slices for the plots.
io::EvaluateStageSummary evaluate(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                  training::TrainResult& trained, const sampling::Dataset& data,
                                  const reference::ExactSolution& truth, const RunContext& ctx);

// The field's predictions at (xi[i], t).
std::vector<double> predict(models::PinnField& field, const std::vector<Eigen::VectorXd>& xi, double t);

}  // namespace pirl::pipeline
