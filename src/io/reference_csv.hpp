// reference.csv: the exact solution on the config's grid.
#pragma once
#include <string>

#include "io/config.hpp"
#include "reference/exact_solution.hpp"

namespace pirl::io {

// One row per (t, ξ) of cfg.grid.t × cfg.grid.xi (t outermost, then ξ_1..ξ_k,
// ξ_k fastest); columns xi_1..xi_k, t, horizon, then phi, V (value problems,
// horizon T − t) or F (safety, horizon t). Both time labels are written
// because the paper's data files confuse them (reference/NOTES.md, item 4).
// Throws RuntimeFailure on a non-finite value. `points` receives the row count.
std::string reference_csv_text(const reference::ExactSolution& sol, const ExperimentConfig& cfg,
                               long* points = nullptr);

}  // namespace pirl::io
