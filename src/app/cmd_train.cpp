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

#include "io/training_json.hpp"
#include "app/commands.hpp"
#include "core/error.hpp"
#include "core/timer.hpp"
#include "io/dataset_csv.hpp"
#include "models/field.hpp"
#include "pipeline/stages.hpp"

namespace pirl::app {

void add_train_options(cxxopts::Options& o) {
  o.add_options()("data", "training data: mc (reduced Monte Carlo, default), exact, or a dataset CSV",
                  cxxopts::value<std::string>()->default_value("mc"))(
      "resume", "continue from <out>/checkpoint.pt (ends bit-identical to an uninterrupted run)");
}

int run_train(const CommandArgs& a) {
  Stopwatch clock;
  io::ExperimentConfig cfg = a.load();
  const std::string data_arg = (*a.parsed)["data"].as<std::string>();
  const io::TrainData source = io::parse_train_data(data_arg);
  using Source = io::TrainData::Source;
  const bool resume = a.parsed->count("resume") > 0;
  // A dataset file is input: validate it before any work, and before the run
  // directory exists.
  sampling::Dataset data;
  const bool from_file = source.source == Source::file;
  if (from_file) {
    io::DatasetExpectation expect;
    expect.k = cfg.k();
    expect.check_problem = true;
    expect.problem = cfg.problem.kind;
    expect.T = cfg.problem.T;
    data = io::read_dataset_csv(source.path, expect);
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
  RunContext ctx = a.context(cfg);
  const io::Problem problem = pipeline::reduce(cfg, ctx);
  // A dataset file that fails its checks under train.strict_data is refused
  // before the run directory exists (the trainer checks it again).
  if (from_file && cfg.train.strict_data)
    training::enforce_data_checks(training::check_data(pipeline::domain(cfg, problem.model()), data), true, ctx,
                                  data.source);
  // Only rank 0 of a distributed run creates and writes the run directory.
  std::optional<io::RunDir> dir_holder;
  if (a.writes()) dir_holder.emplace(a.run_dir(cfg));
  std::vector<double> times = cfg.grid.t;
  for (double t : cfg.evaluate.test_t) times.push_back(t);
  std::sort(times.begin(), times.end());
  const auto exact = pipeline::reference(cfg, problem.model(), times);
  if (source.source == Source::mc) {
    sampling::SimulateOptions so = cfg.simulate;
    so.mode = sampling::SimulateOptions::Mode::reduced;  // --data mc is reduced Monte Carlo on the grid
    so.states.clear();
    data = pipeline::simulate(cfg, problem, so, ctx);
  } else if (source.source == Source::exact) {
    data = pipeline::exact_dataset(cfg, *exact);
  }

  training::TrainResult res;
  try {
    res = pipeline::train(cfg, problem.model(), data, ctx, {out_path, resume, -1});
  } catch (const Interrupted& e) {
    std::vector<std::string> extra;
    if (source.source != Source::mc) extra = {"--data", data_arg};
    extra.push_back("--resume");
    throw Interrupted(e.signal(), std::string(e.what()) + "\nresume with: " + a.command_line(extra));
  }
  if (!a.writes()) return 0;
  const io::RunDir& dir = *dir_holder;
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  auto truth = [&](const Eigen::VectorXd& xi, double t) { return exact->value(xi, t); };
  auto ev = training::evaluate(res.field, pipeline::domain(cfg, problem.model()), truth, &res.selection, &data);
  models::export_torchscript(res.field, dir.file("model.pt").string());
  auto metrics = io::train_metrics_json(res.summary, ev);
  metrics["reference"] = exact->method();
  metrics["data"] = {{"source", data_arg}, {"rows", data.rows.size()}, {"meta", data.meta}};
  metrics["wall_s"] = clock.seconds();
  dir.write_json("metrics.json", metrics);

  const auto& s = res.summary;
  std::printf("trained %lld steps (%s) in %.1f s, %.0f steps/s; data %lld rows (%lld interior, %lld lateral, %s)\n",
              (long long)s.steps_done, enum_name(s.termination), s.train_s, s.steps_per_s, (long long)s.n_data,
              (long long)s.n_data_interior, (long long)s.n_data_lateral, enum_name(s.protocol));
  std::printf("test t = %g: abs err %.5f, pct err %.3f %%", ev.test.t, ev.test.abs_err, ev.test.pct_err);
  if (cfg.problem.kind == reduction::ProblemKind::value) std::printf(", V abs err %.5f", ev.test.v_abs_err);
  std::printf(" (reference %s)\nwrote %s/{model.pt,loss_history.csv,checkpoint.pt,metrics.json}\n",
              exact->method().c_str(), dir.path().string().c_str());
  return 0;
}

}  // namespace pirl::app
