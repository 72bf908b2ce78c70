#include "pipeline/stages.hpp"

#include <cmath>

#include <torch/torch.h>

#include "core/device.hpp"
#include "core/timer.hpp"
#include "sampling/start_points.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"

namespace pirl::pipeline {

io::Problem reduce(const io::ExperimentConfig& cfg, const RunContext& ctx, io::ReduceStageSummary* summary) {
  Stopwatch clock;
  io::Problem p = io::build_problem(cfg, ctx);
  if (summary) {
    summary->reduction = p.reduction;
    summary->features = p.features->describe();
    summary->wall_s = clock.seconds();
  }
  return p;
}

std::unique_ptr<reference::ExactSolution> reference(const io::ExperimentConfig& cfg, const reduction::ReducedModel& model,
                                                    const std::vector<double>& times) {
  return reference::make_exact_solution(model, cfg.problem.T, cfg.grid.xi, times.empty() ? cfg.grid.t : times,
                                        cfg.reference);
}

sampling::Dataset simulate(const io::ExperimentConfig& cfg, const io::Problem& problem,
                           const sampling::SimulateOptions& opt, const RunContext& ctx,
                           sampling::SamplerSummary* summary, const sampling::SamplerControl& control) {
  const auto xi = sampling::tensor_grid(cfg.grid.xi);
  if (opt.mode == sampling::SimulateOptions::Mode::full) {
    std::vector<Eigen::VectorXd> x0 = opt.states;
    if (x0.empty()) {
      sampling::check_feature_range(*problem.features, xi, "grid.xi");
      x0 = sampling::lift_starts(*problem.features, xi, opt.lift, opt.lift_state);
    }
    return sampling::simulate_full(problem.sde, *problem.features, problem.cost, cfg.problem.kind, cfg.problem.T, x0,
                                   cfg.grid.t, opt, ctx, summary, control);
  }
  sampling::check_feature_range(*problem.features, xi, "grid.xi");
  return sampling::simulate_reduced(problem.model(), cfg.problem.kind, cfg.problem.T, xi, cfg.grid.t, opt, ctx,
                                    summary, control);
}

sampling::Dataset exact_dataset(const io::ExperimentConfig& cfg, const reference::ExactSolution& exact) {
  const bool value = cfg.problem.kind == reduction::ProblemKind::value;
  sampling::Dataset data;
  data.k = cfg.k();
  data.problem = cfg.problem.kind;
  for (const auto& p : sampling::tensor_grid(cfg.grid.xi))
    for (double t : cfg.grid.t) {
      sampling::DataRow r;
      r.xi.assign(p.data(), p.data() + p.size());
      r.t = t;
      r.horizon = value ? cfg.problem.T - t : t;
      r.value = exact.value(p, t);
      // log φ for fits in V space (train.data_loss = "log_weighted"): −V
      // from the reference, finite where φ underflows.
      if (value) r.log_value = -exact.cost_to_go(p, t);
      data.rows.push_back(r);
    }
  data.meta["estimator"] = "exact reference (" + exact.method() + ")";
  return data;
}

training::Domain domain(const io::ExperimentConfig& cfg, const reduction::ReducedModel& model) {
  training::Domain dom;
  dom.model = model;
  dom.T = cfg.problem.T;
  dom.xi_axes = cfg.grid.xi;
  dom.t_axis = cfg.grid.t;
  dom.test_t = cfg.evaluate.test_t;
  return dom;
}

training::TrainResult train(const io::ExperimentConfig& cfg, const reduction::ReducedModel& model,
                            const sampling::Dataset& data, const RunContext& ctx, const training::TrainControl& control) {
  return training::train(domain(cfg, model), data, cfg.train, ctx, control);
}

std::vector<double> predict(models::PinnField& field, const std::vector<Eigen::VectorXd>& xi, double t) {
  torch::NoGradGuard ng;
  const int64_t n = int64_t(xi.size());
  const int64_t k = n ? xi[0].size() : 0;
  const auto opts = field->parameters().front().options();  // the run's device and the field's dtype
  auto X = torch::empty({n, k}, torch::kFloat64);
  auto acc = X.accessor<double, 2>();
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < k; ++j) acc[i][j] = xi[size_t(i)][j];
  auto T = torch::full({n, 1}, t, opts);
  auto u = field->forward(X.to(opts), T).to(torch::kCPU, torch::kFloat64).contiguous();
  return std::vector<double>(u.data_ptr<double>(), u.data_ptr<double>() + n);
}

namespace {

io::McSliceError mc_error(const sampling::Dataset& d, const reference::ExactSolution& truth, double t) {
  io::McSliceError e;
  e.t = t;
  for (const auto& r : d.rows) {
    if (std::abs(r.t - t) > 1e-9) continue;
    Eigen::VectorXd xi = Eigen::Map<const Eigen::VectorXd>(r.xi.data(), Eigen::Index(r.xi.size()));
    double tv = truth.value(xi, r.t);
    e.abs_err += std::abs(r.value - tv);
    e.pct_err += std::abs(tv) > 0 ? std::abs(r.value - tv) / std::abs(tv) * 100.0 : 0.0;
    e.mean_se += r.stderr_value;
    ++e.points;
  }
  if (e.points) {
    e.abs_err /= double(e.points);
    e.pct_err /= double(e.points);
    e.mean_se /= double(e.points);
  }
  return e;
}

// The end-to-end errors at states of the full system (evaluate.states).
training::StateEvalSummary state_errors(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                        models::PinnField& field, const RunContext& ctx) {
  training::StateEvalOptions so;
  so.count = cfg.evaluate.states;
  so.lower = cfg.evaluate.states_lower;
  so.upper = cfg.evaluate.states_upper;
  so.times = cfg.evaluate.test_t;
  so.T = cfg.problem.T;
  so.problem = cfg.problem.kind;
  so.reference = cfg.reference;
  so.reduction = cfg.reduction;
  for (const auto& ax : cfg.grid.xi) so.field_box.emplace_back(ax.front(), ax.back());
  std::unique_ptr<systems::FeatureMap> tf;
  std::unique_ptr<systems::FeatureCost> tc;
  if (cfg.evaluate.has_truth) {
    tf = systems::make_features(cfg.evaluate.truth_features, cfg.n(), run_device(ctx));
    tc = std::make_unique<systems::FeatureCost>(cfg.evaluate.truth_cost);
    so.reduction = reduction::ReductionOptions{};  // the truth's own (analytic) reduction
    so.reduction.tolerance = cfg.reduction.tolerance;
  }
  return training::evaluate_at_states(field, problem.sde, *problem.features, tf ? *tf : *problem.features,
                                      tc ? *tc : problem.cost, so, ctx);
}

}  // namespace

io::EvaluateStageSummary evaluate(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                  training::TrainResult& trained, const sampling::Dataset& data,
                                  const reference::ExactSolution& truth, const RunContext& ctx) {
  Stopwatch clock;
  io::EvaluateStageSummary s;
  training::Truth tfn = [&](const Eigen::VectorXd& xi, double t) { return truth.value(xi, t); };
  s.grid = training::evaluate(trained.field, domain(cfg, problem.model()), tfn, &trained.selection, &data);
  for (double t : cfg.grid.t) s.mc_slices.push_back(mc_error(data, truth, t));
  if (!cfg.evaluate.test_t.empty()) s.mc_test = mc_error(data, truth, cfg.evaluate.test_t.front());
  if (cfg.evaluate.states > 0) s.states = state_errors(cfg, problem, trained.field, ctx);
  if (cfg.evaluate.full_check_states > 0) {
    training::FullCheckOptions fo;
    fo.states = cfg.evaluate.full_check_states;
    fo.paths = cfg.evaluate.full_check_paths;
    fo.scale = cfg.evaluate.full_check_scale;
    fo.times = cfg.evaluate.test_t;
    fo.T = cfg.problem.T;
    fo.problem = cfg.problem.kind;
    fo.simulate = cfg.simulate;
    fo.simulate.states.clear();
    for (const auto& ax : cfg.grid.xi) fo.box.emplace_back(ax.front(), ax.back());
    *ctx.log << "  full-dimensional check: " << fo.states << " states x " << fo.paths << " paths of the n = "
             << cfg.n() << " SDE\n";
    s.full_check = training::full_mc_check(trained.field, problem.sde, *problem.features, problem.cost, fo, ctx);
  }
  const auto grid = sampling::tensor_grid(cfg.grid.xi);
  for (double t : cfg.evaluate.test_t) {
    io::SurfaceSlice sl;
    sl.t = t;
    sl.xi = grid;
    sl.pinn = predict(trained.field, grid, t);
    for (const auto& p : grid) sl.exact.push_back(truth.value(p, t));
    for (const auto& r : data.rows)
      if (std::abs(r.t - t) < 1e-9) {
        sl.mc_xi.push_back(Eigen::Map<const Eigen::VectorXd>(r.xi.data(), Eigen::Index(r.xi.size())));
        sl.mc.push_back(r.value);
      }
    s.surfaces.push_back(std::move(sl));
  }
  s.wall_s = clock.seconds();
  return s;
}

}  // namespace pirl::pipeline
