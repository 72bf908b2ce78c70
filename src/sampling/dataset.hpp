// A Monte Carlo (or exact) dataset on (ξ, t): the PINN's training data.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "reduction/reduced_model.hpp"

namespace pirl::sampling {

// One estimate. For value problems value = φ̄(ξ, t) = E exp(-S) with horizon
// T - t; for safety problems value = F̄(ξ, t) with horizon t.
struct DataRow {
  std::vector<double> xi;  // k features
  double t = 0.0;
  double horizon = 0.0;
  double value = 0.0;
  double stderr_value = 0.0;  // standard error of `value`
  int64_t n_paths = 0;        // 0 for exact rows
  // Value problems: log φ̄ = −V̄ and its standard error (delta method), finite
  // even where φ̄ itself underflows (costs of ~1e3). Zero for safety rows.
  double log_value = 0.0;
  double stderr_log = 0.0;
  int64_t source_line = 0;  // line of the CSV file it was read from (0: not read from a file)
};

struct Dataset {
  int k = 0;
  reduction::ProblemKind problem = reduction::ProblemKind::value;
  std::vector<DataRow> rows;
  nlohmann::json meta = nlohmann::json::object();  // system, seed, dt_sim, estimator, wall time
  std::string source;  // the file it was read from (empty: made in memory)

  // "file.csv:12" for a row read from a file, "dataset row 10" otherwise: where
  // messages about row `r` point.
  std::string where(size_t r) const {
    if (!source.empty() && r < rows.size() && rows[r].source_line > 0)
      return source + ":" + std::to_string(rows[r].source_line);
    return "dataset row " + std::to_string(r);
  }
};

}  // namespace pirl::sampling
