// The config and the record of `pirl bench` (training/bench.hpp).
//
// The config is a small schema of its own (not an experiment config):
//   {"name": "...", "threads": 1, "repeats": 5, "warmup_steps": 10, "device": "cpu",
//    "cases": [{"name": "...", "points": 1100, "data_points": 100, "k": 2,
//               "hidden": [32, 32, 32], "activation": "tanh",
//               "dtype": "float32", "steps": 100,
//               "second_order": "generator"}, ...]}
//
// metrics.json: machine, isa, threads, blas_threads, device, repeats, and per
// case cases[i].autograd_ms, cases[i].jet_ms (median ms/step over the
// repeats), cases[i].speedup (autograd_ms / jet_ms), the minima and every
// repeat, flops_per_step and the GFLOP/s of each path (the jet's analytic
// count, models::jet_flops, over the step time), first_loss_rel_diff.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "training/bench.hpp"

namespace pirl::io {

// Reads the bench config at `path` with the --set assignments applied;
// `device` (--device) replaces its "device", which is validated otherwise.
// `resolved` receives every value used (config.resolved.json).
training::BenchOptions read_bench_options(const std::string& path, const std::vector<std::string>& sets,
                                          const std::optional<std::string>& device, nlohmann::json* resolved);

// metrics.json of a bench (without its wall time).
nlohmann::json to_json(const training::BenchSummary& s);

}  // namespace pirl::io
