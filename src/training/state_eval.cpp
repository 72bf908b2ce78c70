#include "training/state_eval.hpp"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "core/device.hpp"
#include "core/rng.hpp"
#include "core/rng_streams.hpp"
#include "reference/exact_solution.hpp"

namespace pirl::training {

namespace {

Eigen::MatrixXd features_of(const systems::FeatureMap& p, const Eigen::MatrixXd& X) {
  torch::NoGradGuard ng;
  return tensor_to_matrix(p.forward(matrix_to_tensor(X, torch::kFloat64)));
}

void accumulate(SliceError& e, double pred, double truth, bool value) {
  const double a = std::abs(pred - truth);
  e.abs_err += a;
  e.pct_err += std::abs(truth) > 0 ? a / std::abs(truth) * 100.0 : 0.0;
  e.max_abs_err = std::max(e.max_abs_err, a);
  if (value) e.v_abs_err += std::abs(-std::log(std::max(pred, 1e-300)) + std::log(std::max(truth, 1e-300)));
  ++e.points;
}

void finish(SliceError& e) {
  if (e.points == 0) return;
  e.abs_err /= double(e.points);
  e.pct_err /= double(e.points);
  e.v_abs_err /= double(e.points);
}

}  // namespace

StateEvalSummary evaluate_at_states(models::PinnField& field, const systems::Sde& sde,
                                    const systems::FeatureMap& features, const systems::FeatureMap& truth_features,
                                    const systems::FeatureCost& truth_cost, const StateEvalOptions& o,
                                    const RunContext& ctx) {
  const int n = sde.dim();
  TORCH_CHECK(int(o.lower.size()) == n && int(o.upper.size()) == n, "evaluate_at_states: the box needs n bounds");
  StateEvalSummary s;
  s.states = o.count;
  s.seed = ctx.seed;
  s.truth_features = truth_features.describe();
  const bool value = o.problem == reduction::ProblemKind::value;

  Eigen::MatrixXd X(o.count, n);
  RandomStream rng(ctx.seed, streams::kStateEval);
  for (int64_t r = 0; r < o.count; ++r)
    for (int j = 0; j < n; ++j) X(r, j) = o.lower[size_t(j)] + (o.upper[size_t(j)] - o.lower[size_t(j)]) * rng.uniform();
  const Eigen::MatrixXd P = features_of(features, X), XI = features_of(truth_features, X);

  for (int64_t r = 0; r < o.count; ++r)
    for (size_t i = 0; i < o.field_box.size() && i < size_t(P.cols()); ++i)
      if (P(r, Eigen::Index(i)) < o.field_box[i].first - 1e-9 || P(r, Eigen::Index(i)) > o.field_box[i].second + 1e-9) {
        ++s.outside_field_box;
        break;
      }

  // The truth: its reduction on level sets spanning the states' ξ range, and
  // an exact solution over that range.
  std::vector<std::vector<double>> region(size_t(XI.cols()));
  for (Eigen::Index i = 0; i < XI.cols(); ++i) {
    const double lo = XI.col(i).minCoeff(), hi = XI.col(i).maxCoeff();
    const int L = 9;
    for (int l = 0; l < L; ++l) region[size_t(i)].push_back(hi > lo ? lo + (hi - lo) * l / (L - 1) : lo + l);
  }
  const auto red = reduction::reduce(sde, truth_features, truth_cost, o.problem, region, o.reduction, ctx);
  s.truth_exact = red.model.exact;
  const auto truth = reference::make_exact_solution(red.model, o.T, region, o.times, o.reference);
  s.truth_method = truth->method();

  torch::NoGradGuard ng;
  const auto opts = field->parameters().front().options();
  const at::Tensor Pt = matrix_to_tensor(P, opts);
  for (double t : o.times) {
    const Eigen::MatrixXd u = tensor_to_matrix(field->forward(Pt, torch::full({o.count, 1}, t, opts)));
    const double* up = u.data();
    SliceError e;
    e.t = t;
    for (int64_t r = 0; r < o.count; ++r) {
      const double tv = truth->value(XI.row(r).transpose(), t);
      accumulate(e, up[r], tv, value);
      accumulate(s.all, up[r], tv, value);
    }
    finish(e);
    s.slices.push_back(e);
  }
  finish(s.all);
  return s;
}

}  // namespace pirl::training
