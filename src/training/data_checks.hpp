// Diagnostics of a training dataset, done once when the trainer receives it:
// what the config knows about the problem that the rows must agree with.
//
//   terminal  value rows at t = T against φ = exp(−r_T(ξ)), within 4 of the
//             rows' standard errors (plus 1e-6 relative, for text round-trips);
//             safety rows at horizon 0, and every safety row outside the safe
//             set {r(ξ) > 0}, against F = 1{r(ξ) > 0}
//   range     φ̄ ≥ 0 always, and φ̄ ≤ 1 (within 4 standard errors) where the
//             costs are non-negative everywhere (quadratic with non-negative
//             weights); F̄ ∈ [0, 1]
//   stderr    Monte Carlo rows (n_paths > 0) off the terminal slice whose
//             standard error is zero, which only a degenerate estimate has
//             (a safety F̄ of exactly 0 or 1, a φ̄ of exactly 1): the weighted
//             data losses would fall back to their floor without saying so
//   coverage  grid times with no row, and (ξ-grid point, time) pairs of the
//             config's grid without a row
//
// Each finding is a warning of the trainer (training::train), a record in
// metrics.json → data_checks and a line of the report; train.strict_data
// makes any finding an input error (exit 2).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "core/context.hpp"
#include "sampling/dataset.hpp"

namespace pirl::training {

struct Domain;

struct DataFinding {
  std::string check;    // "terminal", "range", "stderr" or "coverage"
  int64_t rows = 0;     // rows (or grid points, for coverage) affected
  std::string first;    // where the first one is: "file.csv:12", "dataset row 3" or a grid point
  std::string message;  // one sentence: what disagrees with what
};

struct DataCoverage {
  int64_t grid_times = 0, times_with_rows = 0;
  int64_t grid_points = 0, covered = 0;  // (ξ-grid point, time) pairs
  int64_t off_grid_rows = 0;             // rows at no grid point or time
};

struct DataCheckReport {
  int64_t rows = 0;
  std::vector<std::string> checks;  // the checks that applied to this problem and data
  std::vector<DataFinding> findings;
  DataCoverage coverage;
  bool ok() const { return findings.empty(); }
};

DataCheckReport check_data(const Domain& dom, const sampling::Dataset& data);

// "data check terminal: ..." — one line per finding, for warnings and errors.
std::string describe(const DataFinding& f);

// Each finding as a "train: warning: " line on ctx.log (the writing rank
// only); with `strict`, an InputError naming `source` (the dataset file, or
// empty for data made in memory) and every finding instead.
void enforce_data_checks(const DataCheckReport& rep, bool strict, const RunContext& ctx, const std::string& source);

}  // namespace pirl::training
