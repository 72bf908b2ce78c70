#include "io/problem.hpp"

#include "core/device.hpp"

namespace pirl::io {

Problem build_problem(const ExperimentConfig& cfg, const RunContext& ctx) {
  const bool safety = cfg.problem.kind == reduction::ProblemKind::safety;
  Problem p{systems::Sde::from_options(cfg.system, safety), systems::make_features(cfg.features, cfg.n(), run_device(ctx)),
            systems::FeatureCost(cfg.cost), {}};
  p.reduction = reduction::reduce(p.sde, *p.features, p.cost, cfg.problem.kind, cfg.grid.xi, cfg.reduction, ctx);
  return p;
}

}  // namespace pirl::io
