// pirl control CONFIG [--model MODEL.pt]: closed-loop evaluation of the
// controller u = −σᵀ∇ₓV̂ from a learned value function, against the exact LQ
// controller and zero control, on the full n-dimensional SDE with common
// random numbers; then the importance-sampling refinement of u* at chosen
// states against the naive path-integral estimate.
//
// The value model is `--model`, else control.model: "train" runs the
// reduced-MC + PINN stages of `pirl run` on the config's grid (model.pt lands
// in the run directory; the controller then uses that exported file), or a
// path to a model.pt. The PINN must have been trained on a box that covers
// the states the closed loop visits.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "app/commands.hpp"
#include "control/closed_loop.hpp"
#include "control/controllers.hpp"
#include "control/refine.hpp"
#include "control/value_model.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/machine.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "io/plot.hpp"
#include "io/problem.hpp"
#include "models/field.hpp"
#include "reference/exact_solution.hpp"
#include "reference/riccati.hpp"
#include "sampling/sampler.hpp"
#include "sampling/start_points.hpp"
#include "training/train.hpp"

namespace pirl::app {

void add_control_options(cxxopts::Options& o) {
  o.add_options()("model", "value model (TorchScript model.pt) to use instead of control.model",
                  cxxopts::value<std::string>());
}

namespace {

using nlohmann::json;

std::string fmt(double v, int prec = 4) {
  std::ostringstream s;
  s << std::setprecision(prec) << v;
  return s.str();
}

std::vector<double> vec(const Eigen::VectorXd& v) { return std::vector<double>(v.data(), v.data() + v.size()); }

// Reduced (or full) MC data on the grid, PINN training, export; returns the
// exported model as the controller will use it.
std::shared_ptr<control::ValueModel> train_value_model(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                                       const io::RunDir& dir, const RunContext& ctx, json& out) {
  Stopwatch clock;
  std::ostream& log = *ctx.log;
  const auto& model = problem.model();
  const auto starts = sampling::tensor_grid(cfg.grid.xi);
  sampling::check_feature_range(*problem.features, starts, "grid.xi");
  sampling::SamplerSummary ss;
  sampling::Dataset data;
  log << "[train] value model: " << starts.size() << " start points x " << cfg.simulate.paths << " paths, then "
      << cfg.train.adam_steps << " Adam + " << cfg.train.lbfgs_steps << " L-BFGS steps\n";
  if (cfg.simulate.mode == sampling::SimulateOptions::Mode::reduced) {
    data = sampling::simulate_reduced(model, cfg.problem.kind, cfg.problem.T, starts, cfg.grid.t, cfg.simulate, ctx,
                                      &ss);
  } else {
    auto x0 = sampling::lift_starts(*problem.features, starts, cfg.simulate.lift, cfg.simulate.lift_state);
    data = sampling::simulate_full(problem.sde, *problem.features, problem.cost, cfg.problem.kind, cfg.problem.T, x0,
                                   cfg.grid.t, cfg.simulate, ctx, &ss);
  }
  const double simulate_s = clock.seconds();
  training::Domain dom;
  dom.model = model;
  dom.T = cfg.problem.T;
  dom.xi_axes = cfg.grid.xi;
  dom.t_axis = cfg.grid.t;
  dom.test_t = cfg.evaluate.test_t;
  training::TrainControl tc;
  tc.dir = dir.path();
  auto res = training::train(dom, data, cfg.train, ctx, tc);
  const std::string path = dir.file("model.pt").string();
  models::export_torchscript(res.field, path);
  out = {{"source", "train"}, {"path", path},
         {"simulate", {{"sampler", ss.sampler}, {"paths_per_start", ss.paths_per_start}, {"starts", ss.starts},
                       {"dt_sim", ss.dt_sim}, {"wall_s", simulate_s}}}};
  if (reference::riccati_applies(model)) {
    auto truth = reference::make_exact_solution(model, dom.T, dom.xi_axes, dom.t_axis, cfg.reference);
    training::Truth tfn = [&](const Eigen::VectorXd& xi, double t) { return truth->value(xi, t); };
    auto ev = training::evaluate(res.field, dom, tfn, &res.selection, &data);
    out["train"] = training::metrics_json(res.summary, ev);
  } else {
    out["train"] = training::to_json(res.summary);
  }
  out["wall_s"] = clock.seconds();
  return control::load_value_model(path, cfg.k(), "control.model", run_device(ctx));
}

json stats_json(const control::CostStats& s) {
  return {{"mean", s.mean}, {"se", s.se}, {"sd", s.sd}, {"rollouts", s.n}};
}

json curve_json(const control::RefineCurve& c) {
  return {{"sampler", c.sampler},     {"rollouts", c.rollouts},       {"rmse", c.rmse},
          {"bias", c.bias},           {"sd", c.sd},                   {"rmse_cv", c.rmse_cv},
          {"bias_cv", c.bias_cv},     {"sd_cv", c.sd_cv},             {"sigma2", c.sigma2},
          {"sigma2_cv", c.sigma2_cv}, {"ess_fraction", c.ess_fraction}, {"total_rollouts", c.total_rollouts},
          {"wall_s", c.wall_s},
          {"s_per_rollout", c.total_rollouts ? c.wall_s / double(c.total_rollouts) : 0.0}};
}

json fixed_error_json(const std::vector<control::FixedErrorPoint>& pts) {
  json a = json::array();
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  for (const auto& p : pts)
    a.push_back({{"eps", p.eps}, {"is_rollouts", p.is_n}, {"naive_rollouts", num(p.naive_n)},
                 {"rollouts_ratio", num(p.ratio)}, {"naive_rollouts_fit", num(p.naive_n_fit)},
                 {"rollouts_ratio_fit", num(p.ratio_fit)}, {"how", p.how}});
  return a;
}

// gnuplot style of a controller's curves; the PINN is dashed, as it usually
// lies on top of the optimal controller's.
std::string style(const std::string& kind, const std::string& controller) {
  const char* c = controller == "pinn" ? "#1f77b4" : controller == "optimal" ? "#2ca02c" : "#d62728";
  return kind + " lc rgb '" + c + "'" + (controller == "pinn" ? " dt 2" : "");
}

}  // namespace

int run_control(const CommandArgs& a) {
  Stopwatch total;
  io::ExperimentConfig cfg = a.load();
  const auto& co = cfg.control;
  if (cfg.problem.kind != reduction::ProblemKind::value)
    throw_input("problem.type", "control needs a value problem (optimal control of a cost), got \"safety\"");
  if (co.initial_states.empty() && co.initial_features.empty())
    throw_input("control.initial_states",
                "no initial states: give control.initial_states (full states) or control.initial_features "
                "(feature values, lifted with the minimum-norm lift)");
  const bool model_flag = a.parsed && a.parsed->count("model");
  const std::string model_arg = model_flag ? (*a.parsed)["model"].as<std::string>() : co.model;
  {
    io::ExperimentConfig est = cfg;  // a --model file replaces the training
    est.control.model = model_arg == "train" ? "train" : "file";
    a.check_resources(est);
  }
  RunContext ctx = a.context(cfg);
  std::ostream& log = *ctx.log;

  io::Problem problem = io::build_problem(cfg, ctx);
  const auto& model = problem.model();
  const auto& features = *problem.features;
  std::vector<Eigen::VectorXd> x0 = co.initial_states;
  if (!co.initial_features.empty()) {
    sampling::check_feature_range(features, co.initial_features, "control.initial_features");
    auto lifted = sampling::lift_starts(features, co.initial_features, "min_norm", Eigen::VectorXd());
    x0.insert(x0.end(), lifted.begin(), lifted.end());
  }
  for (size_t i = 0; i < co.refine.states.size(); ++i)
    if (size_t(co.refine.states[i]) >= x0.size())
      throw_input("control.refine.states[" + std::to_string(i) + "]",
                  "index " + std::to_string(co.refine.states[i]) + " but there are " + std::to_string(x0.size()) +
                      " initial states");
  // The value model is needed by the PINN controller and as the refinement's guide.
  const bool need_model =
      std::find(co.controllers.begin(), co.controllers.end(), "pinn") != co.controllers.end() || co.refine.enabled;
  std::shared_ptr<control::ValueModel> value;
  if (need_model && model_arg != "train")
    value = control::load_value_model(model_arg, cfg.k(), model_flag ? "--model" : "control.model", run_device(ctx));

  io::RunDir dir = a.run_dir(cfg);
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  json metrics;
  if (!need_model) {
    metrics["model"] = {{"source", "none"}};
  } else if (model_arg == "train") {
    json m;
    value = train_value_model(cfg, problem, dir, ctx, m);
    metrics["model"] = m;
  } else {
    metrics["model"] = {{"source", "file"}, {"path", model_arg}, {"describe", value->describe()}};
  }
  if (value) metrics["model"]["log_space"] = value->log_space();

  // Controllers.
  std::string why;
  const bool lq = reference::riccati_applies(model, &why) && features.linear_weights() != nullptr && model.exact;
  if (!lq && why.empty()) why = features.linear_weights() ? "the reduction is not exact" : "the features are not linear";
  std::unique_ptr<reference::ReducedRiccati> riccati;
  std::unique_ptr<control::LqController> optimal;
  if (lq) {
    riccati = std::make_unique<reference::ReducedRiccati>(model, cfg.problem.T, std::vector<double>{}, cfg.reference);
    optimal = std::make_unique<control::LqController>(*riccati, cfg.problem.T, features, problem.sde.sigma());
  }
  std::unique_ptr<control::ValueGradientController> pinn;
  if (value) pinn = std::make_unique<control::ValueGradientController>("pinn", value, features, problem.sde.sigma());
  control::ZeroController zero(problem.sde.noise_dim());
  std::vector<const control::Controller*> ctrls;
  std::vector<std::string> notes;
  for (const auto& name : co.controllers) {
    if (name == "pinn") ctrls.push_back(pinn.get());
    if (name == "zero") ctrls.push_back(&zero);
    if (name == "optimal") {
      if (optimal)
        ctrls.push_back(optimal.get());
      else
        notes.push_back("no exact optimal controller: " + why);
    }
  }

  // Closed loop.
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
  log << "[closed loop] " << x0.size() << " initial state(s) x " << co.rollouts << " rollouts, "
      << std::llround(co.horizon / co.dt) << " steps of dt = " << co.dt << ", n = " << cfg.n() << ", controllers:";
  for (const auto* c : ctrls) log << " " << c->name();
  log << "\n";
  auto cl = control::simulate_closed_loop(problem.sde, features, problem.cost, ctrls, x0, clo, ctx);

  auto find = [&](const std::string& name) -> const control::RolloutSet* {
    for (const auto& s : cl.sets)
      if (s.controller == name) return &s;
    return nullptr;
  };
  json cost = json::object();
  json control_s = json::object(), visited = json::object();
  for (const auto& s : cl.sets) {
    cost[s.controller] = stats_json(control::cost_stats(s.cost));
    control_s[s.controller] = s.control_s;
    visited[s.controller] = {{"xi_min", vec(s.xi_min)}, {"xi_max", vec(s.xi_max)},
                             {"outside_grid_fraction", s.outside_fraction}};
    if (s.controller == "pinn" && s.outside_fraction > 0.01)
      notes.push_back("the PINN closed loop spends " + fmt(100 * s.outside_fraction, 3) +
                      "% of its steps outside the grid box the value model was trained on");
  }
  const auto *sp = find("pinn"), *so = find("optimal"), *sz = find("zero");
  if (sp && so) {
    auto g = control::paired_gap(sp->cost, so->cost);
    cost["pinn_gap_pct"] = g.pct;
    cost["pinn_gap_pct_se"] = g.pct_se;
    cost["pinn_excess"] = {{"mean", g.diff}, {"se", g.diff_se}};
  }
  if (sz && so) {
    auto g = control::paired_gap(sz->cost, so->cost);
    cost["zero_gap_pct"] = g.pct;
    cost["zero_gap_pct_se"] = g.pct_se;
  }
  if (sp && sz) {
    auto g = control::paired_gap(sp->cost, sz->cost);
    cost["pinn_vs_zero_pct"] = g.pct;
    cost["pinn_vs_zero_pct_se"] = g.pct_se;
  }
  json per_state = json::array();
  double v_mean = 0.0;
  for (size_t s = 0; s < x0.size(); ++s) {
    json st = {{"features", vec(features.value(x0[s]))}};
    if (optimal) {
      const double v = optimal->value(x0[s], clo.t0);
      st["riccati_value"] = v;
      v_mean += v / double(x0.size());
    }
    for (const auto& set : cl.sets) st[set.controller] = stats_json(control::cost_stats({set.cost[s]}));
    if (sp && so) {
      auto g = control::paired_gap({sp->cost[s]}, {so->cost[s]});
      st["pinn_gap_pct"] = g.pct;
      st["pinn_gap_pct_se"] = g.pct_se;
    }
    per_state.push_back(st);
  }
  if (so) {
    cost["riccati_value"] = v_mean;
    const double se = cost["optimal"]["se"].get<double>();
    cost["optimal_minus_riccati"] = {{"diff", cost["optimal"]["mean"].get<double>() - v_mean}, {"se", se}};
  }
  metrics["cost"] = cost;
  metrics["per_state"] = per_state;
  metrics["closed_loop"] = {{"states", cl.summary.states}, {"rollouts", cl.summary.rollouts},
                            {"steps", cl.summary.steps},   {"dt", cl.summary.dt},
                            {"t0", cl.summary.t0},         {"T", cl.summary.T},
                            {"block", co.block},           {"seed", cl.summary.seed},
                            {"threads", cl.summary.threads}, {"wall_s", cl.summary.wall_s},
                            {"control_s", control_s}, {"visited", visited}};
  for (const auto& n : notes) log << "note: " << n << "\n";
  metrics["notes"] = notes;

  // Per-rollout costs.
  {
    std::ostringstream csv;
    csv.precision(10);
    csv << "state,rollout";
    for (const auto& s : cl.sets) csv << "," << s.controller;
    csv << "\n";
    for (size_t s = 0; s < x0.size(); ++s)
      for (int64_t i = 0; i < co.rollouts; ++i) {
        csv << s << "," << i;
        for (const auto& set : cl.sets) csv << "," << set.cost[s][size_t(i)];
        csv << "\n";
      }
    dir.write_text("control_costs.csv", csv.str());
  }

  // Plots.
  std::vector<std::string> plots;
  json plot_notes = json::array();
  auto plot = [&](const io::PlotSpec& spec, const std::string& name) {
    std::string w;
    if (io::render_png(spec, dir.file(name), &w))
      plots.push_back(name);
    else
      plot_notes.push_back(name + ": " + w);
  };
  {
    std::vector<double> all;
    for (const auto& s : cl.sets)
      for (const auto& c : s.cost) all.insert(all.end(), c.begin(), c.end());
    std::sort(all.begin(), all.end());
    const double lo = all.front(), hi = all[size_t(0.995 * double(all.size() - 1))];
    const int bins = int(co.histogram_bins);
    const double w = (hi - lo) / bins > 0 ? (hi - lo) / bins : 1.0;
    io::PlotSpec spec;
    spec.title = cfg.name + ": realised cost per rollout (" + std::to_string(co.rollouts) + " rollouts x " +
                 std::to_string(x0.size()) + " state(s); top 0.5% not shown)";
    spec.xlabel = "cost";
    spec.ylabel = "density";
    for (auto it = cl.sets.rbegin(); it != cl.sets.rend(); ++it) {
      const auto& s = *it;
      std::vector<double> count(size_t(bins), 0.0);
      double total_n = 0;
      for (const auto& c : s.cost)
        for (double v : c) {
          total_n += 1;
          const int b = int(std::floor((v - lo) / w));
          if (b >= 0 && b < bins) count[size_t(b)] += 1;
        }
      io::Series se;
      auto st = control::cost_stats(s.cost);
      se.title = s.controller + " (mean " + fmt(st.mean) + " +- " + fmt(st.se, 2) + ")";
      se.style = style("histeps lw 2", s.controller);
      for (int b = 0; b < bins; ++b) {
        se.x.push_back(lo + (b + 0.5) * w);
        se.y.push_back(count[size_t(b)] / (total_n * w));
      }
      spec.series.push_back(se);
    }
    plot(spec, "cost_hist.png");
  }
  for (int i = 0; i < cfg.k() && i < 4; ++i) {
    io::PlotSpec spec;
    spec.title = cfg.name + ": xi_" + std::to_string(i + 1) + "(t) of sample rollouts from state 0 (same noise per rollout)";
    spec.xlabel = "t";
    spec.ylabel = "xi_" + std::to_string(i + 1);
    for (auto it = cl.sets.rbegin(); it != cl.sets.rend(); ++it) {  // the PINN drawn last, on top
      const auto& s = *it;
      for (size_t p = 0; p < s.paths.size(); ++p) {
        io::Series se;
        se.title = p == 0 ? s.controller : "";
        se.style = style("lines lw 1", s.controller);
        for (Eigen::Index j = 0; j < s.paths[p].cols(); ++j) {
          se.x.push_back(clo.t0 + double(j) * clo.dt);
          se.y.push_back(s.paths[p](i, j));
        }
        spec.series.push_back(se);
      }
    }
    if (!spec.series.empty()) plot(spec, "trajectories_xi" + std::to_string(i + 1) + ".png");
  }

  // Importance-sampling refinement.
  json refine = json::object();
  if (co.refine.enabled && optimal && pinn) {
    json states = json::array();
    double min_ratio = INFINITY, min_ratio_cv = INFINITY;
    for (size_t q = 0; q < co.refine.states.size(); ++q) {
      const int64_t s = co.refine.states[q];
      log << "[refine] state " << s << ": naive up to " << co.refine.naive_rollouts.back() << " and importance up to "
          << co.refine.is_rollouts.back() << " rollouts x " << co.refine.replications << " replications\n";
      auto r = control::refine_control(problem.sde, features, problem.cost, *pinn, *optimal, x0[size_t(s)], clo.t0,
                                       cfg.problem.T, co.dt, co.refine, ctx, uint64_t(s));
      min_ratio = std::min(min_ratio, r.variance_ratio);
      min_ratio_cv = std::min(min_ratio_cv, r.variance_ratio_cv);
      states.push_back({{"state", s},
                        {"features", vec(r.xi)},
                        {"t", r.t},
                        {"window", r.window},
                        {"steps", r.steps},
                        {"exact_v", vec(r.exact)},
                        {"pinn_v", vec(r.guide)},
                        {"pinn_v_err", r.guide_err},
                        {"naive", curve_json(r.naive)},
                        {"importance", curve_json(r.importance)},
                        {"variance_ratio", r.variance_ratio},
                        {"variance_ratio_cv", r.variance_ratio_cv},
                        {"fixed_error", fixed_error_json(r.fixed_error)},
                        {"fixed_error_cv", fixed_error_json(r.fixed_error_cv)}});
      if (q == 0) {
        io::PlotSpec spec;
        spec.title = cfg.name + ": error of u* estimates at state " + std::to_string(s) + " (t = " + fmt(r.t) +
                     ", window " + fmt(r.window) + "), RMSE over " + std::to_string(co.refine.replications) +
                     " replications";
        spec.xlabel = "rollouts N";
        spec.ylabel = "RMSE |v - v*| (whitened feature coordinates)";
        spec.logx = spec.logy = true;
        auto series = [&](const std::string& title, const std::vector<int64_t>& n, const std::vector<double>& e,
                          const std::string& style) {
          io::Series se{title, {}, {}, {}, style};
          for (size_t i = 0; i < n.size(); ++i) {
            se.x.push_back(double(n[i]));
            se.y.push_back(e[i]);
          }
          spec.series.push_back(se);
        };
        series("naive path integral (u = 0)", r.naive.rollouts, r.naive.rmse, "linespoints pt 7 lw 2 lc rgb '#d62728'");
        series("importance sampling (u = PINN)", r.importance.rollouts, r.importance.rmse,
               "linespoints pt 7 lw 2 lc rgb '#1f77b4'");
        series("naive + control variate", r.naive.rollouts, r.naive.rmse_cv, "linespoints pt 6 dt 2 lc rgb '#d62728'");
        series("importance + control variate", r.importance.rollouts, r.importance.rmse_cv,
               "linespoints pt 6 dt 2 lc rgb '#1f77b4'");
        const double n_lo = double(std::min(r.naive.rollouts.front(), r.importance.rollouts.front()));
        const double n_hi = double(std::max(r.naive.rollouts.back(), r.importance.rollouts.back()));
        if (r.guide_err > 0) spec.series.push_back({"PINN control alone", {n_lo, n_hi}, {r.guide_err, r.guide_err}, {}, "lines dt 3 lc rgb '#555555'"});
        plot(spec, "refine_error.png");
      }
    }
    refine = {{"states", states}, {"variance_ratio_min", min_ratio}, {"variance_ratio_cv_min", min_ratio_cv}};
  } else if (co.refine.enabled) {
    refine = {{"skipped", "needs the exact LQ controller for the errors: " + why}};
  }
  metrics["refine"] = refine;
  metrics["plots"] = plots;
  metrics["plot_notes"] = plot_notes;
  metrics["machine"] = cpu_model_name();
  metrics["wall_s"] = total.seconds();
  dir.write_json("metrics.json", metrics);

  std::printf("%s: %zu state(s) x %lld rollouts, %lld steps of dt = %g (n = %d), closed loop %.2f s\n", cfg.name.c_str(),
              x0.size(), (long long)co.rollouts, (long long)cl.summary.steps, co.dt, cfg.n(), cl.summary.wall_s);
  for (const auto& s : cl.sets) {
    auto st = control::cost_stats(s.cost);
    std::printf("  cost %-8s %10.5f +- %.5f\n", s.controller.c_str(), st.mean, st.se);
  }
  if (so) std::printf("  Riccati value %.5f\n", v_mean);
  if (cost.contains("pinn_gap_pct"))
    std::printf("  PINN gap to optimal: %.3f %% +- %.3f %%\n", cost["pinn_gap_pct"].get<double>(),
                cost["pinn_gap_pct_se"].get<double>());
  if (refine.contains("states"))
    for (const auto& st : refine["states"])
      std::printf("  refine state %lld: variance ratio naive/IS %.3g (control variate %.3g), PINN |v - v*| %.3g\n",
                  (long long)st["state"].get<int64_t>(), st["variance_ratio"].get<double>(),
                  st["variance_ratio_cv"].get<double>(), st["pinn_v_err"].get<double>());
  std::cout << "wrote " << dir.path().string() << "/{metrics.json,control_costs.csv,*.png"
            << (need_model && model_arg == "train" ? ",model.pt" : "") << "}\n";
  return 0;
}

}  // namespace pirl::app
