#include "pipeline/run.hpp"

#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <optional>
#include <sstream>

#include "core/error.hpp"
#include "core/format.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "io/dataset_csv.hpp"
#include "io/reduced_model_json.hpp"
#include "io/reference_csv.hpp"
#include "io/run_report.hpp"
#include "models/field.hpp"
#include "pipeline/stages.hpp"
#include "sampling/start_points.hpp"

namespace pirl::pipeline {

namespace {

void log_reduction(std::ostream& log, const io::Problem& problem) {
  const auto& model = problem.model();
  for (int i = 0; i < model.k(); ++i)
    log << "  xi_" << i + 1 << ": alpha " << model.features[size_t(i)].alpha.describe() << ", drift "
        << model.features[size_t(i)].drift.describe() << "\n";
  log << "  Assumption 1 " << (model.exact ? "holds: the reduction is exact" : "FAILS: the reduction is approximate")
      << "\n";
  for (const auto& n : problem.reduction.notes) log << "  note: " << n << "\n";
}

}  // namespace

namespace {
io::RunSummary run_stages(const io::ExperimentConfig& cfg, const RunContext& ctx, const RunOptions& opt);
}  // namespace

io::RunSummary run(const io::ExperimentConfig& cfg, const RunContext& ctx, const RunOptions& opt) {
  try {
    return run_stages(cfg, ctx, opt);
  } catch (const InputError&) {
    if (opt.dir) opt.dir->discard();
    throw;
  } catch (const RuntimeFailure&) {
    if (opt.dir) opt.dir->discard();  // no half-written run (an interrupt keeps its checkpoint)
    throw;
  }
}

namespace {

// Assumption 1 fails: refuse, unless the config asks to go on with the fit.
void check_exact(const io::ExperimentConfig& cfg, const io::Problem& problem) {
  if (problem.model().exact || cfg.reduction.allow_inexact) return;
  std::string why;
  for (const auto& n : problem.reduction.notes) why += (why.empty() ? "" : "; ") + n;
  throw InputError("reduction: Assumption 1 fails for these features (" + why +
                   "), so the reduced model is only a fit and every number of the run would come from it. "
                   "`pirl reduce` shows the spreads per level set; choose features whose coefficients are "
                   "constant on their level sets, or set reduction.allow_inexact = true to proceed with the "
                   "fitted model (the report then flags every number)");
}

io::RunSummary run_stages(const io::ExperimentConfig& cfg, const RunContext& ctx, const RunOptions& opt) {
  Stopwatch total;
  std::ostream& log = *ctx.log;
  const io::RunDir* dir = opt.dir;
  io::RunSummary s;
  s.name = cfg.name;
  s.source = cfg.source;
  s.command = opt.command;
  s.seed = ctx.seed;
  s.threads = ctx.threads;
  s.n = cfg.n();
  s.k = cfg.k();
  s.safety = cfg.problem.kind == reduction::ProblemKind::safety;
  log << "[1/6 reduce] " << cfg.name << ": n = " << cfg.n() << ", k = " << cfg.k() << "\n";
  io::Problem problem = reduce(cfg, ctx, &s.reduce);
  log_reduction(log, problem);
  check_exact(cfg, problem);
  if (dir) dir->write_resolved_config(cfg.resolved, opt.command, ctx.seed, ctx.threads);
  if (dir) dir->write_json("reduced_model.json", io::to_json(problem.model()));

  Stopwatch clock;
  log << "[2/6 reference] ";
  auto truth = reference(cfg, problem.model());
  const std::string ref_csv = io::reference_csv_text(*truth, cfg, &s.reference.points);
  if (dir) dir->write_text("reference.csv", ref_csv);
  s.reference.solver = truth->summary();
  s.reference.wall_s = clock.seconds();
  log << truth->method() << " (" << truth->summary().reason << "), " << s.reference.points << " points\n";

  // Monte Carlo data on the grid (one path set per start serves all times).
  clock.reset();
  sampling::SimulateOptions so = cfg.simulate;
  so.states.clear();  // training data lives on the grid
  log << "[3/6 simulate] " << sampling::tensor_grid(cfg.grid.xi).size() << " start points x " << so.paths
      << " paths (" << (so.mode == sampling::SimulateOptions::Mode::reduced ? "reduced" : "full-dimensional") << ")\n";
  const sampling::Dataset data = simulate(cfg, problem, so, ctx, &s.simulate.sampler);
  if (dir) io::write_dataset_csv(dir->file("dataset.csv"), data);
  s.simulate.wall_s = clock.seconds();

  clock.reset();
  log << "[4/6 train] protocol " << enum_name(cfg.train.protocol) << ", " << cfg.train.adam_steps << " Adam + "
      << cfg.train.lbfgs_steps << " L-BFGS steps\n";
  training::TrainControl control;
  if (dir) control.dir = dir->path();
  training::TrainResult res;
  try {
    res = train(cfg, problem.model(), data, ctx, control);
  } catch (const Interrupted& e) {
    if (!opt.resume_hint) throw;
    throw Interrupted(e.signal(), std::string(e.what()) + opt.resume_hint(cfg, dir ? dir->path() : std::filesystem::path()));
  }
  if (dir) models::export_torchscript(res.field, dir->file("model.pt").string());
  s.train = res.summary;
  s.train_stage_s = clock.seconds();

  clock.reset();
  log << "[5/6 evaluate]\n";
  s.evaluate = evaluate(cfg, problem, res, data, *truth, ctx);
  if (s.evaluate.states)
    log << "  at " << s.evaluate.states->states << " states: " << (s.safety ? "F" : "phi") << " pct_err "
        << format_number(s.evaluate.states->all.pct_err, 3) << "% against " << s.evaluate.states->truth_method
        << (cfg.evaluate.has_truth ? " of the truth's features" : "") << "\n";

  if (const auto& fc = s.evaluate.full_check) {
    log << "  full-dimensional check: PINN vs MC " << format_number(fc->pct_err, 3) << "% at " << fc->rows.size()
        << " states, " << format_number(100.0 * fc->within_3se, 3) << "% within 3 SE (median SE "
        << format_number((s.safety ? 1.0 : 100.0) * fc->median_rel_se, 3) << (s.safety ? " of F" : "% of phi") << ")\n";
    if (dir) {
      std::ostringstream csv;
      csv.precision(12);
      csv << "state";
      for (int i = 0; i < cfg.k(); ++i) csv << ",xi" << i + 1;
      csv << ",t,mc,mc_se,pinn\n";
      for (size_t q = 0; q < fc->rows.size(); ++q) {
        const auto& r = fc->rows[q];
        csv << q;
        for (int i = 0; i < r.xi.size(); ++i) csv << "," << r.xi[i];
        csv << "," << r.t << "," << r.mc << "," << r.se << "," << r.pinn << "\n";
      }
      dir->write_text("full_check.csv", csv.str());
    }
  }

  log << "[6/6 plots + report]\n";
  if (dir) io::plot_run(*dir, cfg, res.summary.history, s);
  s.evaluate_stage_s = clock.seconds();
  s.total_s = total.seconds();
  if (dir) {
    dir->write_text("report.md", io::run_report_md(cfg, s));
    const nlohmann::json metrics = io::to_json(s);
    dir->write_json("metrics.json", metrics);
    if (opt.on_done) opt.on_done(cfg, metrics, dir->path());
  }
  return s;
}

}  // namespace

nlohmann::json run(const io::Experiment& ex, const RunContext& ctx, const RunOptions& opt) {
  if (!ex.is_sweep()) return io::to_json(run(ex.base, ctx, opt));
  Stopwatch total;
  std::ostream& log = *ctx.log;
  if (ctx.progress) {
    log << "sweep " << ex.base.name << ": " << ex.points.size() << " points over";
    for (const auto& ax : ex.axes) log << " " << ax.key << " (" << ax.values.size() << ")";
    log << "\n";
  }
  if (opt.dir) opt.dir->write_resolved_config(ex.base.resolved, opt.command, ctx.seed, ctx.threads);
  std::vector<nlohmann::json> points;
  for (size_t i = 0; i < ex.points.size(); ++i) {
    const auto& p = ex.points[i];
    if (ctx.progress) log << "\n=== sweep point " << i + 1 << "/" << ex.points.size() << ": " << p.label << "\n";
    std::optional<io::RunDir> sub;
    RunOptions po = opt;
    if (opt.dir) po.dir = &sub.emplace(opt.dir->path() / p.slug);
    points.push_back(io::to_json(run(p.config, ctx, po)));
  }
  if (!opt.dir) return nlohmann::json{{"points", points}};
  return io::write_sweep(*opt.dir, ex, points, ctx, total.seconds());
}

}  // namespace pirl::pipeline
