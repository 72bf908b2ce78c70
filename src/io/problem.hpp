// Everything a command needs from a config before it simulates, solves or
// trains: the SDE, the feature map, the feature-space cost and the reduction.
#pragma once
#include <memory>

#include "core/context.hpp"
#include "io/config.hpp"
#include "reduction/reduce.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::io {

struct Problem {
  systems::Sde sde;                                 // nominal feedback included for safety problems
  std::unique_ptr<systems::FeatureMap> features;
  systems::FeatureCost cost;
  reduction::ReductionSummary reduction;           // reduced model + Assumption-1 report

  const reduction::ReducedModel& model() const { return reduction.model; }
};

// Builds the system and runs the comparison-theorem reduction on the config's
// feature grid.
Problem build_problem(const ExperimentConfig& cfg, const RunContext& ctx);

}  // namespace pirl::io
