// pirl reduce CONFIG: α/β of each feature and the Assumption-1 check.
#include <cstdio>
#include <iostream>

#include "app/commands.hpp"
#include "core/timer.hpp"
#include "pipeline/stages.hpp"
#include "io/reduced_model_json.hpp"
#include "reduction/reduce.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::app {

int run_reduce(const CommandArgs& a) {
  Stopwatch clock;
  io::ExperimentConfig cfg = a.load();
  a.check_resources(cfg);
  io::RunDir dir = a.run_dir(cfg);
  RunContext ctx = a.context(cfg);

  const io::Problem problem = pipeline::reduce(cfg, ctx);
  const auto& summary = problem.reduction;
  const auto& sde = problem.sde;
  const auto& features = problem.features;

  nlohmann::json model = io::to_json(summary.model);
  nlohmann::json metrics = io::to_json(summary);
  metrics["wall_s"] = clock.seconds();
  metrics["n"] = cfg.n();
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  dir.write_json("reduced_model.json", model);
  dir.write_json("metrics.json", metrics);

  std::cout << "system   " << sde.describe() << "\nfeatures " << features->describe()
            << "\nmethod   " << summary.method << ", " << summary.states_sampled
            << " states on level sets\n";
  for (int i = 0; i < summary.model.k(); ++i) {
    const auto& f = summary.model.features[size_t(i)];
    const auto& r = summary.features[size_t(i)];
    std::printf("xi_%d: alpha = %-28s spread %.2e | drift alpha*beta = %-28s spread %.2e\n", i + 1,
                f.alpha.describe().c_str(), r.spread_a, f.drift.describe().c_str(), r.spread_drift);
  }
  std::printf("cross-diffusion %.2e\nexact: %s (tolerance %.1e)\n", summary.model.cross_diffusion,
              summary.model.exact ? "true" : "false", summary.tolerance);
  for (const auto& n : summary.notes) std::cout << "  note: " << n << "\n";
  std::cout << "wrote " << dir.path().string() << "/{reduced_model.json,metrics.json} in "
            << clock.seconds() << " s\n";
  return 0;
}

}  // namespace pirl::app
