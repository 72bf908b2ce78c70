// pirl run CONFIG: the whole pipeline of an experiment.
//
//   reduce -> exact reference -> Monte Carlo data -> PINN training ->
//   evaluation (PINN and MC against the reference) -> plots -> report.md
//
// Every stage writes into the one run directory; metrics.json gathers the
// figures of all stages under stable keys (documented in the README).
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>

#include <torch/torch.h>

#include "app/commands.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/machine.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "io/dataset_csv.hpp"
#include "io/plot.hpp"
#include "io/problem.hpp"
#include "io/reduced_model_json.hpp"
#include "io/reference_csv.hpp"
#include "io/variants.hpp"
#include "models/field.hpp"
#include "reference/exact_solution.hpp"
#include "sampling/sampler.hpp"
#include "sampling/start_points.hpp"
#include "training/state_eval.hpp"
#include "training/train.hpp"

namespace pirl::app {

namespace {

std::string fmt(double v, int prec = 4) {
  std::ostringstream s;
  s << std::setprecision(prec) << v;
  return s.str();
}

// Errors of the Monte Carlo estimates themselves against the reference, on
// the rows of one time slice (the paper's metrics).
struct McError {
  double t = 0, abs_err = 0, pct_err = 0, mean_se = 0;
  int64_t points = 0;
};

McError mc_error(const sampling::Dataset& d, const reference::ExactSolution& truth, double t) {
  McError e;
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

// PINN predictions at the given (ξ, t) rows.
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

}  // namespace

nlohmann::json run_experiment(const CommandArgs& a, const io::ExperimentConfig& cfg, const io::RunDir& dir) {
  Stopwatch total;
  RunContext ctx = a.context(cfg);
  std::ostream& log = *ctx.log;
  const bool safety = cfg.problem.kind == reduction::ProblemKind::safety;
  const char* quantity = safety ? "F" : "phi";
  nlohmann::json metrics;
  nlohmann::json stages;
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);

  // 1. Reduce.
  Stopwatch clock;
  log << "[1/6 reduce] " << cfg.name << ": n = " << cfg.n() << ", k = " << cfg.k() << "\n";
  io::Problem problem = io::build_problem(cfg, ctx);
  const auto& model = problem.model();
  dir.write_json("reduced_model.json", io::to_json(model));
  metrics["reduce"] = io::to_json(problem.reduction);
  metrics["reduce"].erase("features");
  metrics["reduce"]["features"] = io::to_json(model)["features"];
  metrics["exact"] = model.exact;
  stages["reduce_s"] = clock.seconds();
  for (int i = 0; i < model.k(); ++i)
    log << "  xi_" << i + 1 << ": alpha " << model.features[size_t(i)].alpha.describe() << ", drift "
        << model.features[size_t(i)].drift.describe() << "\n";
  log << "  Assumption 1 " << (model.exact ? "holds: the reduction is exact" : "FAILS: the reduction is approximate")
      << "\n";
  for (const auto& n : problem.reduction.notes) log << "  note: " << n << "\n";

  // 2. Exact reference.
  clock.reset();
  log << "[2/6 reference] ";
  auto truth = reference::make_exact_solution(model, cfg.problem.T, cfg.grid.xi, cfg.grid.t, cfg.reference);
  long ref_points = 0;
  dir.write_text("reference.csv", io::reference_csv_text(*truth, cfg, &ref_points));
  stages["reference_s"] = clock.seconds();
  metrics["reference"] = {{"method", truth->method()}, {"reason", truth->summary().reason},
                          {"points", ref_points}, {"wall_s", clock.seconds()}};
  log << truth->method() << " (" << truth->summary().reason << "), " << ref_points << " points\n";

  // 3. Monte Carlo data on the grid (one path set per start serves all times).
  clock.reset();
  const auto starts = sampling::tensor_grid(cfg.grid.xi);
  sampling::SamplerSummary ss;
  sampling::Dataset data;
  log << "[3/6 simulate] " << starts.size() << " start points x " << cfg.simulate.paths << " paths ("
      << (cfg.simulate.mode == sampling::SimulateOptions::Mode::reduced ? "reduced" : "full-dimensional")
      << ")\n";
  if (cfg.simulate.mode == sampling::SimulateOptions::Mode::reduced) {
    data = sampling::simulate_reduced(model, cfg.problem.kind, cfg.problem.T, starts, cfg.grid.t, cfg.simulate,
                                      ctx, &ss);
  } else {
    auto x0 = sampling::lift_starts(*problem.features, starts, cfg.simulate.lift, cfg.simulate.lift_state);
    data = sampling::simulate_full(problem.sde, *problem.features, problem.cost, cfg.problem.kind, cfg.problem.T,
                                   x0, cfg.grid.t, cfg.simulate, ctx, &ss);
  }
  io::write_dataset_csv(dir.file("dataset.csv"), data);
  stages["simulate_s"] = clock.seconds();
  metrics["simulate"] = {{"sampler", ss.sampler},   {"estimator", ss.estimator},
                         {"paths", ss.paths},       {"paths_per_start", ss.paths_per_start},
                         {"dt_sim", ss.dt_sim},     {"wall_s", ss.wall_s},
                         {"paths_per_s", ss.paths_per_s}, {"normals_per_s", ss.normals_per_s}};

  // 4. Train.
  clock.reset();
  training::Domain dom;
  dom.model = model;
  dom.T = cfg.problem.T;
  dom.xi_axes = cfg.grid.xi;
  dom.t_axis = cfg.grid.t;
  dom.test_t = cfg.evaluate.test_t;
  log << "[4/6 train] protocol " << cfg.train.protocol << ", " << cfg.train.adam_steps << " Adam + "
      << cfg.train.lbfgs_steps << " L-BFGS steps\n";
  training::TrainControl control;
  control.dir = dir.path();
  training::TrainResult res;
  try {
    res = training::train(dom, data, cfg.train, ctx, control);
  } catch (const Interrupted& e) {
    CommandArgs t = a;
    t.command = "train";
    t.out = dir.path();
    t.out_given = true;
    std::string point;
    if (cfg.resolved.contains("sweep_point"))
      point = " (this is sweep point " + cfg.resolved["sweep_point"].get<std::string>() +
              ": add its assignments as --set key=value)";
    throw Interrupted(e.signal(), std::string(e.what()) + "\n`pirl run` does not resume; to continue the training: " +
                                      t.command_line({"--data", dir.file("dataset.csv").string(), "--resume"}) + point);
  }
  models::export_torchscript(res.field, dir.file("model.pt").string());
  stages["train_s"] = clock.seconds();

  // 5. Evaluate PINN and MC against the reference.
  clock.reset();
  log << "[5/6 evaluate]\n";
  training::Truth tfn = [&](const Eigen::VectorXd& xi, double t) { return truth->value(xi, t); };
  auto ev = training::evaluate(res.field, dom, tfn, &res.selection, &data);
  nlohmann::json tm = training::metrics_json(res.summary, ev);
  for (auto it = tm.begin(); it != tm.end(); ++it) metrics[it.key()] = it.value();
  std::vector<McError> mc_slices;
  for (double t : cfg.grid.t) mc_slices.push_back(mc_error(data, *truth, t));
  nlohmann::json mcj = nlohmann::json::array();
  for (const auto& e : mc_slices)
    mcj.push_back({{"t", e.t}, {"abs_err", e.abs_err}, {"pct_err", e.pct_err}, {"mean_stderr", e.mean_se}});
  metrics["mc"] = {{"slices", mcj}};
  if (!cfg.evaluate.test_t.empty()) {
    McError te = mc_error(data, *truth, cfg.evaluate.test_t.front());
    metrics["mc"]["test"] = {{"t", te.t}, {"abs_err", te.abs_err}, {"pct_err", te.pct_err}};
  }

  // End-to-end errors at states of the full system (evaluate.states).
  nlohmann::json state_eval;
  if (cfg.evaluate.states > 0) {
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
    auto se = training::evaluate_at_states(res.field, problem.sde, *problem.features, tf ? *tf : *problem.features,
                                           tc ? *tc : problem.cost, so, ctx);
    state_eval = training::to_json(se);
    metrics["state_eval"] = state_eval;
    log << "  at " << se.states << " states: " << quantity << " pct_err " << fmt(se.all.pct_err, 3) << "% against "
        << se.truth_method << (cfg.evaluate.has_truth ? " of the truth's features" : "") << "\n";
  }

  // 6. Plots and report.
  log << "[6/6 plots + report]\n";
  std::vector<std::string> plots, plot_notes;
  auto plot = [&](const io::PlotSpec& spec, const std::string& name) {
    std::string why;
    if (io::render_png(spec, dir.file(name), &why))
      plots.push_back(name);
    else
      plot_notes.push_back(name + ": " + why);
  };
  for (double t : cfg.evaluate.test_t) {
    std::vector<Eigen::VectorXd> pts = starts;
    auto pred = predict(res.field, pts, t);
    io::PlotSpec sp;
    sp.title = cfg.name + ": " + quantity + " at t = " + fmt(t) + " (horizon " +
               fmt(safety ? t : cfg.problem.T - t) + ")";
    io::Series ex{"exact (" + truth->method() + ")", {}, {}, {}, cfg.k() == 2 ? "points pt 6 ps 1.2" : "lines lw 2"};
    io::Series pn{"PINN", {}, {}, {}, cfg.k() == 2 ? "points pt 7 ps 0.7" : "lines dt 2 lw 2"};
    io::Series mc{"Monte Carlo", {}, {}, {}, "points pt 2 ps 0.8"};
    for (size_t i = 0; i < pts.size(); ++i) {
      double tv = truth->value(pts[i], t);
      auto add = [&](io::Series& s, double v) {
        s.x.push_back(pts[i][0]);
        if (cfg.k() == 2) {
          s.y.push_back(pts[i][1]);
          s.z.push_back(v);
        } else {
          s.y.push_back(v);
        }
      };
      add(ex, tv);
      add(pn, pred[i]);
    }
    for (const auto& r : data.rows)
      if (std::abs(r.t - t) < 1e-9) {
        mc.x.push_back(r.xi[0]);
        if (cfg.k() == 2) {
          mc.y.push_back(r.xi[1]);
          mc.z.push_back(r.value);
        } else {
          mc.y.push_back(r.value);
        }
      }
    if (cfg.k() > 2) continue;
    sp.three_d = cfg.k() == 2;
    sp.xlabel = "xi_1";
    sp.ylabel = cfg.k() == 2 ? "xi_2" : quantity;
    sp.zlabel = quantity;
    sp.series = {ex, pn, mc};
    plot(sp, "surface_t" + fmt(t) + ".png");
  }
  {
    io::PlotSpec sp;
    sp.title = cfg.name + ": training loss";
    sp.xlabel = "step";
    sp.ylabel = "loss";
    sp.logy = true;
    io::Series l{"total", {}, {}, {}, "lines lw 2"}, p{"PDE residual", {}, {}, {}, "lines"},
        d{"data", {}, {}, {}, "lines"};
    for (const auto& h : res.summary.history) {
      if (h.loss > 0) { l.x.push_back(double(h.step)); l.y.push_back(h.loss); }
      if (h.pde > 0) { p.x.push_back(double(h.step)); p.y.push_back(h.pde); }
      if (h.data > 0) { d.x.push_back(double(h.step)); d.y.push_back(h.data); }
    }
    sp.series = {l, p, d};
    plot(sp, "loss.png");
  }
  {
    io::PlotSpec sp;
    sp.title = cfg.name + ": mean absolute error of " + quantity + " vs t";
    sp.xlabel = "t";
    sp.ylabel = "mean |error|";
    sp.logy = true;
    io::Series pn{"PINN", {}, {}, {}, "linespoints pt 7"}, mc{"Monte Carlo", {}, {}, {}, "linespoints pt 2"};
    for (const auto& s : ev.slices) {
      pn.x.push_back(s.t);
      pn.y.push_back(s.abs_err);
    }
    for (const auto& e : mc_slices) {
      mc.x.push_back(e.t);
      mc.y.push_back(e.abs_err);
    }
    sp.series = {pn, mc};
    plot(sp, "error_vs_t.png");
  }
  metrics["plots"] = plots;
  stages["evaluate_s"] = clock.seconds();
  stages["total_s"] = total.seconds();
  metrics["stages"] = stages;
  metrics["wall_s"] = total.seconds();

  // report.md
  std::ostringstream r;
  r << "# " << cfg.name << "\n\n"
    << "Generated by `pirl run " << cfg.source << "` on " << today_utc() << ", " << cpu_model_name() << ", seed "
    << a.seed << ", " << a.threads << " thread(s). Wall time " << format_duration(total.seconds()) << ".\n\n"
    << "## Reduction\n\n"
    << "n = " << cfg.n() << " states, k = " << cfg.k() << " features (" << problem.features->describe()
    << "). Method: " << problem.reduction.method << ". Assumption 1 "
    << (model.exact ? "**holds**: the reduction is exact." : "**fails**: the reduced model is an approximation.")
    << "\n\n| feature | alpha(xi) | drift alpha*beta(xi) | spread of a | spread of a*b |\n|---|---|---|---|---|\n";
  for (int i = 0; i < model.k(); ++i)
    r << "| xi_" << i + 1 << " | " << model.features[size_t(i)].alpha.describe() << " | "
      << model.features[size_t(i)].drift.describe() << " | " << fmt(problem.reduction.features[size_t(i)].spread_a, 2)
      << " | " << fmt(problem.reduction.features[size_t(i)].spread_drift, 2) << " |\n";
  for (const auto& n : problem.reduction.notes) r << "\n- " << n;
  r << "\n## Reference\n\n" << truth->method() << ": " << truth->summary().reason << ".\n\n"
    << "## Data\n\n" << ss.sampler << " Monte Carlo (" << ss.estimator << "), " << ss.paths_per_start
    << " paths per start point, " << ss.starts << " start points, dt_sim = " << ss.dt_sim << ", "
    << fmt(ss.wall_s, 3) << " s.\n\n"
    << "## Training\n\n"
    << "Protocol `" << res.summary.protocol << "`: " << res.summary.n_data << " data rows ("
    << res.summary.n_data_interior << " interior, " << res.summary.n_data_lateral << " on the lateral faces), "
    << res.summary.n_collocation << " collocation points; " << res.summary.adam_steps << " Adam + "
    << res.summary.lbfgs_steps << " L-BFGS steps, derivatives via " << res.summary.derivatives << ", "
    << res.summary.dtype << ", " << fmt(res.summary.train_s, 3) << " s (" << fmt(res.summary.steps_per_s, 3)
    << " steps/s). Final loss " << fmt(res.summary.final_loss, 3) << ".\n\n"
    << "## Errors against the exact reference\n\n"
    << "Paper's metrics (appendix): absolute error = mean |pred - truth|, percentage error = mean |pred - truth| / "
       "|truth| x 100, over the slice.\n\n"
    << "| slice | horizon | PINN abs | PINN % | MC abs | MC % |\n|---|---|---|---|---|---|\n";
  for (size_t i = 0; i < ev.slices.size(); ++i) {
    const auto& s = ev.slices[i];
    const auto& m = mc_slices[i];
    bool test = false;
    for (double t : cfg.evaluate.test_t) test |= std::abs(t - s.t) < 1e-9;
    r << "| t = " << fmt(s.t) << (test ? " (test)" : "") << " | " << fmt(safety ? s.t : cfg.problem.T - s.t)
      << " | " << fmt(s.abs_err, 3) << " | " << fmt(s.pct_err, 3) << " | " << fmt(m.abs_err, 3) << " | "
      << fmt(m.pct_err, 3) << " |\n";
  }
  r << "\nTest slice(s): PINN abs " << fmt(ev.test.abs_err, 3) << ", pct " << fmt(ev.test.pct_err, 3) << "%";
  if (!safety) r << ", |V error| " << fmt(ev.test.v_abs_err, 3);
  r << "; on test points never used as data: pct " << fmt(ev.test_unseen.pct_err, 3) << "% ("
    << ev.test_unseen.points << " points).\n\n";
  if (state_eval.is_object()) {
    r << "## Errors at states of the full system\n\n"
      << state_eval["states"].get<int64_t>() << " states x uniform in the box evaluate.states; the PINN at (p(x), t) "
      << "against the exact " << state_eval["truth"]["method"].get<std::string>() << " solution at (xi(x), t) of "
      << (cfg.evaluate.has_truth ? "the truth's features (" + state_eval["truth"]["features"].get<std::string>() + ")"
                                 : std::string("the config's own features"))
      << ". " << state_eval["outside_field_box"].get<int64_t>()
      << " of the states map outside the PINN's feature grid.\n\n| slice | horizon | % error | abs error |"
      << (safety ? "" : " abs error of V |") << "\n|---|---|---|---|" << (safety ? "" : "---|") << "\n";
    for (const auto& e : state_eval["slices"]) {
      const double t = e["t"].get<double>();
      r << "| t = " << fmt(t) << " | " << fmt(safety ? t : cfg.problem.T - t) << " | "
        << fmt(e["pct_err"].get<double>(), 3) << " | " << fmt(e["abs_err"].get<double>(), 3) << " |";
      if (!safety) r << " " << fmt(e["v_abs_err"].get<double>(), 3) << " |";
      r << "\n";
    }
    r << "\n";
  }
  r << "## Plots\n\n";
  for (const auto& p : plots) r << "![" << p << "](" << p << ")\n\n";
  for (const auto& n : plot_notes) r << "- not drawn: " << n << "\n";
  dir.write_text("report.md", r.str());
  dir.write_json("metrics.json", metrics);

  std::printf("%s: test %s pct_err %.3f%%, abs_err %.3g (MC %.3f%%); exact=%s; %s\n", cfg.name.c_str(), quantity,
              ev.test.pct_err, ev.test.abs_err,
              metrics["mc"].contains("test") ? metrics["mc"]["test"]["pct_err"].get<double>() : NAN,
              model.exact ? "true" : "false", format_duration(total.seconds()).c_str());
  std::cout << "wrote " << dir.path().string() << "/{report.md,metrics.json,model.pt,dataset.csv,reference.csv,"
            << "*.png}\n";
  return metrics;
}

int run_pipeline(const CommandArgs& a) {
  io::Experiment ex = a.load_experiment();
  // Every run of a sweep must fit: check them all before the first starts.
  if (ex.is_sweep())
    for (const auto& p : ex.points) a.check_resources(p.config);
  else
    a.check_resources(ex.base);
  io::RunDir dir = a.run_dir(ex.base);
  if (ex.is_sweep()) return run_sweep(a, ex, dir);
  run_experiment(a, ex.base, dir);
  return 0;
}

}  // namespace pirl::app
