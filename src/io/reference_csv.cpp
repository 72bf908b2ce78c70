#include "io/reference_csv.hpp"

#include <cmath>
#include <iomanip>
#include <sstream>

#include "core/error.hpp"

namespace pirl::io {

std::string reference_csv_text(const reference::ExactSolution& sol, const ExperimentConfig& cfg, long* points) {
  const bool safety = cfg.problem.kind == reduction::ProblemKind::safety;
  const double T = cfg.problem.T;
  const int k = cfg.k();
  std::ostringstream csv;
  csv << std::setprecision(17);
  for (int i = 0; i < k; ++i) csv << "xi_" << i + 1 << ",";
  csv << "t,horizon," << (safety ? "F" : "phi,V") << "\n";
  long rows = 0;
  Eigen::VectorXd xi(k);
  std::vector<size_t> idx(size_t(k), 0);
  for (double t : cfg.grid.t) {
    std::fill(idx.begin(), idx.end(), 0);
    for (;;) {
      for (int i = 0; i < k; ++i) xi[i] = cfg.grid.xi[size_t(i)][idx[size_t(i)]];
      // Grid labels at 12 digits so that 1.1 reads as 1.1, values at full precision.
      csv << std::setprecision(12);
      for (int i = 0; i < k; ++i) csv << xi[i] << ",";
      csv << t << "," << (safety ? t : T - t) << "," << std::setprecision(17);
      const double v = sol.value(xi, t);
      if (!std::isfinite(v)) throw RuntimeFailure("reference: non-finite value at t = " + std::to_string(t));
      if (safety)
        csv << v << "\n";
      else
        csv << v << "," << sol.cost_to_go(xi, t) << "\n";
      ++rows;
      int i = k - 1;
      while (i >= 0 && ++idx[size_t(i)] == cfg.grid.xi[size_t(i)].size()) {
        idx[size_t(i)] = 0;
        --i;
      }
      if (i < 0) break;
    }
  }
  if (points) *points = rows;
  return csv.str();
}

}  // namespace pirl::io
