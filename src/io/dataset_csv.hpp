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
#include <istream>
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

// What the caller knows about the dataset it needs; unknown parts unchecked.
struct DatasetExpectation {
  int k = -1;                  // feature columns (< 0: any)
  bool check_problem = false;  // the meta file's problem must be `problem`
  reduction::ProblemKind problem = reduction::ProblemKind::value;
  double T = -1.0;             // > 0: times lie in [0, T] and horizons are T − t (value) or t (safety)
};

// Reads and validates a dataset CSV: the header must hold xi_1..xi_k, t,
// horizon, value, stderr and n_paths; every cell must be a finite number
// (n_paths a non-negative integer, stderr >= 0); the rows of one start point
// (equal ξ) must be sorted by t; there must be at least one row.
// Errors are InputErrors naming the file, line and column. The meta file is
// read when present (it sets `problem`, and the quantity: for "V" the value
// column is V̄ and the row gets value = φ̄ = exp(−V̄), log_value = −V̄; for
// "phi" log_value = log φ̄), so that a dataset in memory always holds φ̄ or F̄.
sampling::Dataset read_dataset_csv(const std::filesystem::path& path, const DatasetExpectation& expect);
sampling::Dataset read_dataset_csv(const std::filesystem::path& path, int expected_k = -1);

// The same from text: `source` names it in messages, `meta` is the meta
// file's text (empty: none) and `meta_source` its name.
sampling::Dataset parse_dataset_csv(std::istream& in, const std::string& source, const std::string& meta,
                                    const std::string& meta_source, const DatasetExpectation& expect);

// `pirl train --data`: reduced Monte Carlo on the grid ("mc"), the exact
// reference ("exact"), or the path of a dataset file.
struct TrainData {
  enum class Source { mc, exact, file };
  Source source = Source::mc;
  std::string path;  // Source::file
};
TrainData parse_train_data(const std::string& arg);

}  // namespace pirl::io
