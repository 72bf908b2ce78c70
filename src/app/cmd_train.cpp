// pirl train CONFIG [--data exact|mc|FILE.csv] [--resume]: trains the PINN of
// the config's reduced PDE, evaluates it against the exact reference and
// exports it. Writes into the run directory: model.pt (TorchScript),
// checkpoint.pt, loss_history.csv, metrics.json, config.resolved.json.
//
// Data: "mc" (default) simulates the reduced model on the config's grid with
// the config's `simulate` options (≤ simulate.paths paths per point), exactly
// as `pirl run` does; "exact" uses noise-free reference values (for smoke
// tests and well-posedness studies); anything else is a dataset CSV.
#include <algorithm>
#include <optional>
#include <cstdio>
#include <iostream>

#include "app/commands.hpp"
#include "core/error.hpp"
#include "core/timer.hpp"
#include "io/dataset_csv.hpp"
#include "io/problem.hpp"
#include "models/field.hpp"
#include "reference/exact_solution.hpp"
#include "training/train.hpp"
#if __has_include("sampling/sampler.hpp")
#include "sampling/sampler.hpp"
#define PIRL_HAVE_SAMPLER 1
#endif

namespace pirl::app {

void add_train_options(cxxopts::Options& o) {
  o.add_options()("data", "training data: mc (reduced Monte Carlo, default), exact, or a dataset CSV",
                  cxxopts::value<std::string>()->default_value("mc"))(
      "resume", "continue from <out>/checkpoint.pt (ends bit-identical to an uninterrupted run)");
}

namespace {

std::vector<Eigen::VectorXd> grid_points(const std::vector<std::vector<double>>& axes) {
  std::vector<Eigen::VectorXd> pts(1, Eigen::VectorXd(0));
  for (const auto& ax : axes) {
    std::vector<Eigen::VectorXd> next;
    for (const auto& p : pts)
      for (double x : ax) {
        Eigen::VectorXd q(p.size() + 1);
        q << p, x;
        next.push_back(q);
      }
    pts.swap(next);
  }
  return pts;
}

}  // namespace

int run_train(const CommandArgs& a) {
  Stopwatch clock;
  io::ExperimentConfig cfg = a.load();
  const std::string data_arg = (*a.parsed)["data"].as<std::string>();
  const bool resume = a.parsed->count("resume") > 0;
  // A dataset file is input: validate it before any work, and before the run
  // directory exists.
  sampling::Dataset data;
  const bool from_file = data_arg != "mc" && data_arg != "exact";
  if (from_file) {
    io::DatasetExpectation expect;
    expect.k = cfg.k();
    expect.check_problem = true;
    expect.problem = cfg.problem.kind;
    expect.T = cfg.problem.T;
    data = io::read_dataset_csv(data_arg, expect);
  }
  {
    io::ResourceOptions ro;
    ro.train_data = data_arg;
    ro.data_rows = from_file ? int64_t(data.rows.size()) : -1;
    a.check_resources(cfg, ro);
  }
  const auto out_path = a.run_dir_path(cfg);
  if (resume && !std::filesystem::exists(out_path / "checkpoint.pt") &&
      !std::filesystem::exists(out_path / "checkpoint.prev.pt"))
    throw InputError("--resume: no checkpoint at " + (out_path / "checkpoint.pt").string() +
                     " (nor checkpoint.prev.pt): nothing to resume; run without --resume");
  // Only rank 0 of a distributed run creates and writes the run directory.
  std::optional<io::RunDir> dir_holder;
  if (a.writes()) dir_holder.emplace(a.run_dir(cfg));
  RunContext ctx = a.context(cfg);

  io::Problem problem = io::build_problem(cfg, ctx);
  training::Domain dom;
  dom.model = problem.model();
  dom.T = cfg.problem.T;
  dom.xi_axes = cfg.grid.xi;
  dom.t_axis = cfg.grid.t;
  dom.test_t = cfg.evaluate.test_t;

  std::vector<double> times = cfg.grid.t;
  for (double t : cfg.evaluate.test_t) times.push_back(t);
  std::sort(times.begin(), times.end());
  auto exact = reference::make_exact_solution(dom.model, dom.T, dom.xi_axes, times, cfg.reference);

  if (data_arg == "mc") {
#ifdef PIRL_HAVE_SAMPLER
    data = sampling::simulate_reduced(dom.model, cfg.problem.kind, dom.T, grid_points(dom.xi_axes), dom.t_axis,
                                      cfg.simulate, ctx);
#else
    throw InputError("--data mc: the reduced sampler (sampling/sampler.hpp) is not built; use --data exact");
#endif
  } else if (data_arg == "exact") {
    data.k = dom.k();
    data.problem = cfg.problem.kind;
    for (const auto& p : grid_points(dom.xi_axes))
      for (double t : dom.t_axis) {
        sampling::DataRow r;
        r.xi.assign(p.data(), p.data() + p.size());
        r.t = t;
        r.horizon = cfg.problem.kind == reduction::ProblemKind::value ? dom.T - t : t;
        r.value = exact->value(p, t);
        // log φ for fits in V space (train.data_loss = "log_weighted"):
        // −V from the reference, finite where φ underflows.
        if (cfg.problem.kind == reduction::ProblemKind::value) r.log_value = -exact->cost_to_go(p, t);
        data.rows.push_back(r);
      }
    data.meta["estimator"] = "exact reference (" + exact->method() + ")";
  }

  training::TrainResult res;
  try {
    res = training::train(dom, data, cfg.train, ctx, {out_path, resume, -1});
  } catch (const Interrupted& e) {
    std::vector<std::string> extra;
    if (data_arg != "mc") extra = {"--data", data_arg};
    extra.push_back("--resume");
    throw Interrupted(e.signal(), std::string(e.what()) + "\nresume with: " + a.command_line(extra));
  }
  if (!a.writes()) return 0;
  const io::RunDir& dir = *dir_holder;
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  auto truth = [&](const Eigen::VectorXd& xi, double t) { return exact->value(xi, t); };
  auto ev = training::evaluate(res.field, dom, truth, &res.selection, &data);
  models::export_torchscript(res.field, dir.file("model.pt").string());
  auto metrics = training::metrics_json(res.summary, ev);
  metrics["reference"] = exact->method();
  metrics["data"] = {{"source", data_arg}, {"rows", data.rows.size()}, {"meta", data.meta}};
  metrics["wall_s"] = clock.seconds();
  dir.write_json("metrics.json", metrics);

  const auto& s = res.summary;
  std::printf("trained %lld steps (%s) in %.1f s, %.0f steps/s; data %lld rows (%lld interior, %lld lateral, %s)\n",
              (long long)s.steps_done, s.termination.c_str(), s.train_s, s.steps_per_s, (long long)s.n_data,
              (long long)s.n_data_interior, (long long)s.n_data_lateral, s.protocol.c_str());
  std::printf("test t = %g: abs err %.5f, pct err %.3f %%", ev.test.t, ev.test.abs_err, ev.test.pct_err);
  if (cfg.problem.kind == reduction::ProblemKind::value) std::printf(", V abs err %.5f", ev.test.v_abs_err);
  std::printf(" (reference %s)\nwrote %s/{model.pt,loss_history.csv,checkpoint.pt,metrics.json}\n",
              exact->method().c_str(), dir.path().string().c_str());
  return 0;
}

}  // namespace pirl::app
