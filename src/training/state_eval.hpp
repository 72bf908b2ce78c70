// End-to-end errors of a trained field at states x of the full system.
//
// The grid errors of training::evaluate compare the PINN with the reference
// of its own reduced model on its own feature grid. With analytic features
// that reference is the ground truth; with a learned feature map ξ̂ = p_θ(x)
// it is not (the reduced model in ξ̂ is fitted, and its grid is the image of
// the training box). Here the comparison is made where both pipelines meet:
// at states x drawn uniformly in a box, the field at (p(x), t) against the
// exact solution of the truth's reduction at (ξ(x), t).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "core/context.hpp"
#include "models/field.hpp"
#include "reduction/reduce.hpp"
#include "reference/options.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"
#include "training/train.hpp"

namespace pirl::training {

struct StateEvalOptions {
  int64_t count = 2000;                  // states drawn uniformly in [lower, upper] (streams::kStateEval)
  std::vector<double> lower, upper;      // the box (n entries each)
  std::vector<double> times;             // slices evaluated (the test slices)
  double T = 1.0;                        // the problem's final time / horizon
  reduction::ProblemKind problem = reduction::ProblemKind::value;
  reference::ReferenceOptions reference; // how the truth's exact solution is computed
  reduction::ReductionOptions reduction; // how the truth is reduced
  // The field's own feature grid, per feature (min, max): states whose p(x)
  // falls outside are counted (the field extrapolates there).
  std::vector<std::pair<double, double>> field_box;
};

struct StateEvalSummary {
  std::vector<SliceError> slices;  // one per time, errors as in training::evaluate
  SliceError all;                  // every slice together
  int64_t states = 0;
  int64_t outside_field_box = 0;   // states with p(x) outside the field's grid
  std::string truth_method;        // the exact solution's method
  bool truth_exact = false;        // Assumption 1 held for the truth's features
  std::string truth_features;      // describe() of the truth's feature map
  uint64_t seed = 0;
};

// `features` is the field's feature map (learned or analytic); the truth is
// `truth_features` with `truth_cost` on the same `sde`.
StateEvalSummary evaluate_at_states(models::PinnField& field, const systems::Sde& sde,
                                    const systems::FeatureMap& features, const systems::FeatureMap& truth_features,
                                    const systems::FeatureCost& truth_cost, const StateEvalOptions& options,
                                    const RunContext& ctx);


}  // namespace pirl::training
