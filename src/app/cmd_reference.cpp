// pirl reference CONFIG: exact φ (value) or F (safety) on the config's grid.
//
// reference.csv has one row per (t, ξ) of the tensor grid cfg.grid.t ×
// cfg.grid.xi (t outermost, then ξ_1, ..., ξ_k with ξ_k fastest) and the
// columns xi_1..xi_k, t, horizon, then phi, V (value problems, horizon
// T − t) or F (safety problems, horizon t). Both labels are written because
// the paper's data files confuse them (reference/NOTES.md, item 4).
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <limits>
#include <sstream>

#include "app/commands.hpp"
#include "core/error.hpp"
#include "core/timer.hpp"
#include "pipeline/stages.hpp"
#include "io/reference_csv.hpp"
#include "reference/exact_solution.hpp"

namespace pirl::app {

int run_reference(const CommandArgs& a) {
  Stopwatch clock;
  io::ExperimentConfig cfg = a.load();
  a.check_resources(cfg);
  io::RunDir dir = a.run_dir(cfg);
  RunContext ctx = a.context(cfg);

  const io::Problem problem = pipeline::reduce(cfg, ctx);
  const auto& model = problem.model();
  const double T = cfg.problem.T;
  auto sol = reference::make_exact_solution(model, T, cfg.grid.xi, cfg.grid.t, cfg.reference);
  const auto& s = sol->summary();

  const int k = cfg.k();
  long points = 0;
  const std::string csv = io::reference_csv_text(*sol, cfg, &points);

  nlohmann::json metrics;
  metrics["method"] = enum_name(s.method);
  metrics["reason"] = s.reason;
  metrics["problem"] = reduction::to_string(model.problem);
  metrics["T"] = T;
  metrics["k"] = k;
  metrics["points"] = points;
  metrics["exact_reduction"] = model.exact;
  if (s.method == reference::ReferenceSolver::riccati) {
    metrics["ode_check"] = s.ode_check;
  } else {
    metrics["fd_points"] = s.fd_points;
    nlohmann::json dom = nlohmann::json::array();
    for (const auto& d : s.fd_domain) dom.push_back({d.first, d.second});
    metrics["fd_domain"] = dom;
    metrics["fd_min_spacing"] = s.fd_min_spacing;
    metrics["fd_steps"] = s.fd_steps;
    metrics["fd_dt"] = s.fd_dt;
  }
  metrics["solve_s"] = s.wall_s;
  metrics["wall_s"] = clock.seconds();
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  dir.write_text("reference.csv", csv);
  dir.write_json("metrics.json", metrics);

  std::cout << "problem  " << reduction::to_string(model.problem) << ", T = " << T << ", k = " << k
            << (model.exact ? "" : " (reduction NOT exact)") << "\nmethod   " << enum_name(s.method) << ": " << s.reason << "\n";
  if (s.method == reference::ReferenceSolver::riccati) {
    std::printf("         closed form vs RK45: max |diff| %.2e\n", s.ode_check);
  } else {
    for (size_t i = 0; i < s.fd_points.size(); ++i)
      std::printf("         grid %zu: %d points on [%.4g, %.4g], finest spacing %.3g\n", i + 1, s.fd_points[i],
                  s.fd_domain[i].first, s.fd_domain[i].second, s.fd_min_spacing[i]);
    std::printf("         %d time steps, dt <= %.3g\n", s.fd_steps, s.fd_dt);
  }
  std::cout << "wrote " << dir.path().string() << "/{reference.csv,metrics.json} (" << points << " points) in "
            << clock.seconds() << " s\n";
  return 0;
}

}  // namespace pirl::app
