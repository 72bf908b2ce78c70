// The Monte Carlo dataset as CSV, the exchange format between `pirl simulate`
// and the PINN trainer.
//
//   xi_1,...,xi_k,t,horizon,value,stderr,n_paths
//
// One row per (start point, grid time). `value` is φ̄ (value problems,
// quantity "phi"), V̄ = −log φ̄ (quantity "V") or F̄ (safety, quantity "F");
// `stderr` is its standard error; `horizon` is T − t (value) or t (safety).
// Numbers are written with 17 significant digits, so a read-back is exact.
// Metadata (system, seed, dt_sim, estimator, quantity, wall time) lives in
// "<name>.meta.json" beside the CSV ("dataset.csv" -> "dataset.meta.json").
#pragma once
#include <filesystem>
#include <string>

#include "sampling/dataset.hpp"

namespace pirl::io {

// The meta file that belongs to a dataset CSV.
std::filesystem::path dataset_meta_path(const std::filesystem::path& csv);

// The CSV text of `d`; the value column follows d.meta["quantity"] ("V": V̄
// and its delta-method standard error, otherwise `value`/`stderr_value`).
std::string dataset_csv_text(const sampling::Dataset& d);

// Writes the CSV and its meta file atomically (RuntimeFailure on I/O errors).
void write_dataset_csv(const std::filesystem::path& path, const sampling::Dataset& d);

// Reads and validates a dataset CSV: the header must hold xi_1..xi_k, t,
// horizon, value, stderr and n_paths; every cell must be a finite number
// (n_paths a non-negative integer). `expected_k` (when ≥ 0) is the feature
// count the caller needs. Errors are InputErrors naming the file, line and
// column. The meta file is read when present (it sets `problem` and
// `log_value`: −value for quantity "V", log value for "phi").
sampling::Dataset read_dataset_csv(const std::filesystem::path& path, int expected_k = -1);

}  // namespace pirl::io
