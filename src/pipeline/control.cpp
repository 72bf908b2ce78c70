#include "pipeline/control.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <memory>
#include <optional>
#include <sstream>

#include "control/closed_loop.hpp"
#include "control/controllers.hpp"
#include "control/refine.hpp"
#include "control/value_model.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/format.hpp"
#include "core/machine.hpp"
#include "core/timer.hpp"
#include "io/control_report.hpp"
#include "models/field.hpp"
#include "pipeline/stages.hpp"
#include "reference/riccati.hpp"
#include "sampling/start_points.hpp"

namespace pirl::pipeline {

namespace {

// control.initial_states, then control.initial_features lifted with the
// minimum-norm lift; control.refine.states index into them.
std::vector<Eigen::VectorXd> initial_states(const io::ExperimentConfig& cfg, const systems::FeatureMap& features) {
  const auto& co = cfg.control;
  std::vector<Eigen::VectorXd> x0 = co.initial_states;
  if (!co.initial_features.empty()) {
    sampling::check_feature_range(features, co.initial_features, "control.initial_features");
    auto lifted = sampling::lift_starts(features, co.initial_features, sampling::Lift::min_norm, Eigen::VectorXd());
    x0.insert(x0.end(), lifted.begin(), lifted.end());
  }
  for (size_t i = 0; i < co.refine.states.size(); ++i)
    if (size_t(co.refine.states[i]) >= x0.size())
      throw_input("control.refine.states[" + std::to_string(i) + "]",
                  "index " + std::to_string(co.refine.states[i]) + " but there are " + std::to_string(x0.size()) +
                      " initial states");
  return x0;
}

// Monte Carlo data on the grid, PINN training, export; returns the exported
// model as the controller will use it.
std::shared_ptr<control::ValueModel> train_value_model(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                                       const io::RunDir* dir, const RunContext& ctx,
                                                       io::ControlModelSummary& out) {
  Stopwatch clock;
  const auto& model = problem.model();
  *ctx.log << "[train] value model: " << sampling::tensor_grid(cfg.grid.xi).size() << " start points x "
           << cfg.simulate.paths << " paths, then " << cfg.train.adam_steps << " Adam + " << cfg.train.lbfgs_steps
           << " L-BFGS steps\n";
  sampling::SimulateOptions so = cfg.simulate;
  so.states.clear();  // the training data lives on the grid
  const sampling::Dataset data = simulate(cfg, problem, so, ctx, &out.sampler);
  out.simulate_s = clock.seconds();
  training::TrainControl tc;
  if (dir) tc.dir = dir->path();
  auto res = train(cfg, model, data, ctx, tc);
  out.source = io::ModelSource::train;
  // Every rank holds the same trained field and loads it as the controller
  // will, from TorchScript: rank 0 from the run directory, the others from a
  // file of their own (a run directory need not be shared between ranks).
  const std::filesystem::path own =
      std::filesystem::temp_directory_path() /
      ("pirl_control_rank" + std::to_string(ctx.rank()) + "_" + std::to_string(::getpid()) + ".pt");
  const std::string path = dir ? dir->file("model.pt").string() : own.string();
  models::export_torchscript(res.field, path);
  if (dir) out.path = path;
  out.train = res.summary;
  if (reference::riccati_applies(model)) {
    auto truth = reference(cfg, model);
    training::Truth tfn = [&](const Eigen::VectorXd& xi, double t) { return truth->value(xi, t); };
    out.eval = training::evaluate(res.field, domain(cfg, model), tfn, &res.selection, &data);
  }
  out.wall_s = clock.seconds();
  auto loaded = control::load_value_model(path, cfg.k(), "control.model", run_device(ctx));
  if (!dir) {
    std::error_code ec;
    std::filesystem::remove(own, ec);
  }
  return loaded;
}

// The controllers of control.controllers that exist for this problem.
struct Controllers {
  std::string why_not_lq;  // why there is no exact optimal controller
  std::unique_ptr<reference::ReducedRiccati> riccati;
  std::unique_ptr<control::LqController> optimal;
  std::unique_ptr<control::ValueGradientController> pinn;
  std::unique_ptr<control::ZeroController> zero;
  std::vector<const control::Controller*> used;
};

// The PINN controller acts on the config's features (`problem`); the exact LQ
// controller exists where `paid` (the config, or its evaluate.truth) is a
// linear-quadratic problem with an exact reduction onto linear features.
Controllers make_controllers(const io::ExperimentConfig& cfg, const io::Problem& problem, const io::Problem& paid,
                             const std::shared_ptr<control::ValueModel>& value, std::vector<std::string>& notes) {
  const auto& model = paid.model();
  const auto& lq_features = *paid.features;
  Controllers c;
  std::string& why = c.why_not_lq;
  const bool lq = reference::riccati_applies(model, &why) && lq_features.linear_weights() != nullptr && model.exact;
  if (!lq && why.empty())
    why = lq_features.linear_weights() ? "the reduction is not exact"
                                       : "the features are not linear (evaluate.truth would give the system's own)";
  if (lq) {
    c.riccati = std::make_unique<reference::ReducedRiccati>(model, cfg.problem.T, std::vector<double>{}, cfg.reference);
    c.optimal = std::make_unique<control::LqController>(*c.riccati, cfg.problem.T, lq_features, paid.sde.sigma());
  }
  if (value)
    c.pinn = std::make_unique<control::ValueGradientController>("pinn", value, *problem.features, problem.sde.sigma());
  c.zero = std::make_unique<control::ZeroController>(problem.sde.noise_dim());
  for (const control::ControllerKind kind : cfg.control.controllers) {
    switch (kind) {
      case control::ControllerKind::pinn: c.used.push_back(c.pinn.get()); break;
      case control::ControllerKind::zero: c.used.push_back(c.zero.get()); break;
      case control::ControllerKind::optimal:
        if (c.optimal)
          c.used.push_back(c.optimal.get());
        else
          notes.push_back("no exact optimal controller: " + why);
        break;
    }
  }
  return c;
}

control::ClosedLoopOptions closed_loop_options(const io::ExperimentConfig& cfg) {
  const auto& co = cfg.control;
  control::ClosedLoopOptions clo;
  clo.rollouts = co.rollouts;
  clo.dt = co.dt;
  clo.T = cfg.problem.T;
  clo.t0 = cfg.problem.T - co.horizon;
  clo.block = co.block;
  clo.keep_paths = co.keep_paths;
  clo.box_lo.resize(cfg.k());
  clo.box_hi.resize(cfg.k());
  for (int i = 0; i < cfg.k(); ++i) {
    clo.box_lo[i] = cfg.grid.xi[size_t(i)].front();
    clo.box_hi[i] = cfg.grid.xi[size_t(i)].back();
  }
  return clo;
}

// The system's own problem when the config's features are learned
// (evaluate.truth: the features and cost whose reduction is exact): its
// features reduced on level sets spanning the initial states' ξ ± 2, by the
// truth's own (analytic) reduction.
io::Problem truth_problem(const io::ExperimentConfig& cfg, const std::vector<Eigen::VectorXd>& x0,
                          const RunContext& ctx) {
  io::ExperimentConfig t = cfg;
  t.features = cfg.evaluate.truth_features;
  t.cost = cfg.evaluate.truth_cost;
  t.reduction = reduction::ReductionOptions{};
  t.reduction.tolerance = cfg.reduction.tolerance;
  const auto map = systems::make_features(t.features, cfg.n());
  const int k = map->output_dim();
  t.grid.xi.assign(size_t(k), {});
  for (int i = 0; i < k; ++i) {
    double lo = INFINITY, hi = -INFINITY;
    for (const auto& x : x0) {
      const double v = map->value(x)[i];
      lo = std::min(lo, v - 2.0);
      hi = std::max(hi, v + 2.0);
    }
    for (int l = 0; l < 9; ++l) t.grid.xi[size_t(i)].push_back(lo + (hi - lo) * l / 8.0);
  }
  return reduce(t, ctx);
}

// The value model: none (no controller needs one), trained here or loaded.
std::shared_ptr<control::ValueModel> value_model(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                                 const RunContext& ctx, const ControlRunOptions& opt,
                                                 const std::shared_ptr<control::ValueModel>& loaded,
                                                 const io::RunDir* dir, io::ControlModelSummary& m) {
  std::shared_ptr<control::ValueModel> value = loaded;
  if (!loaded && opt.model_file.empty()) {
    value = train_value_model(cfg, problem, dir, ctx, m);
  } else if (loaded) {
    m.source = io::ModelSource::file;
    m.path = opt.model_file;
    m.describe = loaded->describe();
  }
  if (value) m.log_space = value->log_space();
  return value;
}

}  // namespace

void check_control_config(const io::ExperimentConfig& cfg) {
  const auto& co = cfg.control;
  if (cfg.problem.kind != reduction::ProblemKind::value)
    throw_input("problem.type", "control needs a value problem (optimal control of a cost), got \"safety\"");
  if (co.initial_states.empty() && co.initial_features.empty())
    throw_input("control.initial_states",
                "no initial states: give control.initial_states (full states) or control.initial_features "
                "(feature values, lifted with the minimum-norm lift)");
}

io::ControlSummary control(const io::ExperimentConfig& cfg, const RunContext& ctx, const ControlRunOptions& opt) {
  Stopwatch total;
  check_control_config(cfg);
  const auto& co = cfg.control;
  std::ostream& log = *ctx.log;
  const io::Problem problem = reduce(cfg, ctx);
  const auto& features = *problem.features;
  const std::vector<Eigen::VectorXd> x0 = initial_states(cfg, features);
  // The value model is needed by the PINN controller and as the refinement's guide.
  const bool need_model =
      std::find(co.controllers.begin(), co.controllers.end(), control::ControllerKind::pinn) != co.controllers.end() || co.refine.enabled;
  std::shared_ptr<control::ValueModel> loaded;
  if (need_model && !opt.model_file.empty())
    loaded = control::load_value_model(opt.model_file, cfg.k(), opt.model_key, run_device(ctx));

  // Only rank 0 of a distributed run creates and writes the run directory.
  std::optional<io::RunDir> dir_holder;
  if (ctx.writes()) {
    dir_holder.emplace(opt.open_dir());
    dir_holder->write_resolved_config(cfg.resolved, opt.command, ctx.seed, ctx.threads);
  }
  const io::RunDir* dir = dir_holder ? &*dir_holder : nullptr;
  io::ControlSummary s;
  s.name = cfg.name;
  s.n = cfg.n();
  s.k = cfg.k();
  s.rollouts = co.rollouts;
  s.block = co.block;
  auto value = need_model ? value_model(cfg, problem, ctx, opt, loaded, dir, s.model) : nullptr;
  // The closed loops pay the truth's cost when there is one: the learned
  // features' decoder cost is only an approximation of it.
  std::optional<io::Problem> truth;
  if (cfg.evaluate.has_truth) {
    truth = truth_problem(cfg, x0, ctx);
    s.costs = "evaluate.truth";
    log << "[truth] the closed loops pay the cost of evaluate.truth: " << truth->features->describe() << ", "
        << truth->cost.describe() << (truth->model().exact ? " (exact reduction)" : " (approximate reduction)") << "\n";
  }
  const io::Problem& paid = truth ? *truth : problem;
  Controllers c = make_controllers(cfg, problem, paid, value, s.notes);

  control::ClosedLoopOptions clo = closed_loop_options(cfg);
  if (truth) clo.box_features = &features;  // the value model's box is in the config's features
  log << "[closed loop] " << x0.size() << " initial state(s) x " << co.rollouts << " rollouts, "
      << std::llround(co.horizon / co.dt) << " steps of dt = " << co.dt << ", n = " << cfg.n() << ", controllers:";
  for (const auto* u : c.used) log << " " << u->name();
  log << "\n";
  s.closed_loop = control::simulate_closed_loop(paid.sde, *paid.features, paid.cost, c.used, x0, clo, ctx);
  for (size_t i = 0; i < c.used.size(); ++i)  // the sets are in c.used's order
    if (c.used[i] == c.pinn.get() && s.closed_loop.sets[i].outside_fraction > 0.01)
      s.notes.push_back("the PINN closed loop spends " + format_number(100 * s.closed_loop.sets[i].outside_fraction, 3) +
                        "% of its steps outside the grid box the value model was trained on");
  for (const auto& x : x0) {
    io::ControlState st;
    st.features = features.value(x);
    if (c.optimal) st.riccati_value = c.optimal->value(x, clo.t0);
    s.states.push_back(st);
  }
  for (const auto& n : s.notes) log << "note: " << n << "\n";
  if (dir) dir->write_text("control_costs.csv", io::control_costs_csv(s));

  // Importance-sampling refinement.
  if (co.refine.enabled && c.optimal && c.pinn) {
    s.refine_ran = true;
    for (const int64_t q : co.refine.states) {
      log << "[refine] state " << q << ": naive up to " << co.refine.naive_rollouts.back() << " and importance up to "
          << co.refine.is_rollouts.back() << " rollouts x " << co.refine.replications << " replications\n";
      s.refine.push_back({q, control::refine_control(paid.sde, *paid.features, paid.cost, *c.pinn, *c.optimal,
                                                     x0[size_t(q)], clo.t0, cfg.problem.T, co.dt, co.refine, ctx,
                                                     uint64_t(q))});
    }
  } else if (co.refine.enabled) {
    s.refine_skipped = "needs the exact LQ controller for the errors: " + c.why_not_lq;
  }
  if (dir) io::plot_control(*dir, cfg, s);
  s.machine = cpu_model_name();
  s.wall_s = total.seconds();
  if (dir) dir->write_json("metrics.json", io::to_json(s));
  return s;
}

}  // namespace pirl::pipeline
