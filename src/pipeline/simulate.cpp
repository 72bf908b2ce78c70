#include "pipeline/simulate.hpp"

#include <sys/resource.h>

#include <cmath>

#include "core/checked_file.hpp"
#include "core/checkpoint.hpp"
#include "core/error.hpp"
#include "core/interrupt.hpp"
#include "core/timer.hpp"
#include "io/dataset_csv.hpp"
#include "io/simulate_report.hpp"
#include "pipeline/stages.hpp"
#include "sampling/normals.hpp"
#include "sampling/sampler_state.hpp"
#include "sampling/start_points.hpp"

namespace pirl::pipeline {

namespace {

double process_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return double(u.ru_utime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec) + double(u.ru_stime.tv_sec) +
         1e-6 * double(u.ru_stime.tv_usec);
}

// The run's identity: its resolved config and seed (a resume must be the same run).
uint64_t fingerprint(const io::ExperimentConfig& cfg, const RunContext& ctx) {
  const std::string id = cfg.resolved.dump() + "|seed=" + std::to_string(ctx.seed);
  return fnv1a64(id.data(), id.size());
}

CheckpointFile checkpoint_file(const SimulateRunOptions& opt) {
  return CheckpointFile(opt.checkpoint, {sampling::kSimulateCheckpointKind, sampling::kSimulateCheckpointVersion});
}

// An interrupted run saves its finished work units (simulate.checkpoint, the
// one before it kept as simulate.prev.checkpoint) and the statistics so far
// (dataset.partial.csv), then stops.
[[noreturn]] void save_interrupted(const io::RunDir& dir, const SimulateRunOptions& opt, const sampling::SamplerState& state,
                                   uint64_t fp, const sampling::SamplerSummary& s, sampling::Dataset& d, int sig) {
  checkpoint_file(opt).save(sampling::sampler_state_bytes(state), fp);
  d.meta["partial"] = {{"units_done", s.units_done}, {"units", s.units}};
  io::write_dataset_csv(dir.file("dataset.partial.csv"), d);
  throw Interrupted(sig, "simulate: interrupted by " + signal_name(sig) + " after " + std::to_string(s.units_done) +
                             " of " + std::to_string(s.units) + " work units; partial statistics (" +
                             std::to_string(d.rows.size()) + " rows, n_paths per row): " +
                             dir.file("dataset.partial.csv").string() + "; state: " + opt.checkpoint.string() +
                             "\n" + opt.resume_hint);
}

void check_finite(const sampling::Dataset& d) {
  for (size_t i = 0; i < d.rows.size(); ++i) {
    const auto& r = d.rows[i];
    if (!std::isfinite(r.value) || !std::isfinite(r.stderr_value) || !std::isfinite(r.log_value) ||
        !std::isfinite(r.stderr_log))
      throw RuntimeFailure("simulate: non-finite estimate in row " + std::to_string(i + 1) + " (t = " +
                           std::to_string(r.t) + ")");
  }
}

}  // namespace

io::SimulateRunSummary simulate_run(const io::ExperimentConfig& cfg, const RunContext& ctx,
                                    const SimulateRunOptions& opt) {
  Stopwatch clock;
  const io::Problem problem = reduce(cfg, ctx);
  if (cfg.simulate.mode == sampling::SimulateOptions::Mode::reduced && !problem.model().exact && ctx.writes())
    *ctx.log << "pirl simulate: note: Assumption 1 does not hold within tolerance; the reduced process is "
                "an approximation (see pirl reduce)\n";
  io::SimulateRunSummary out;
  out.threads = ctx.threads;
  // The generator's own throughput on one core, measured in this run, so
  // that the sampler's normals/s per core can be read against it.
  out.rng_raw_normals_per_s = ctx.writes() ? sampling::measure_normal_throughput(size_t(1) << 24) : 0.0;

  const uint64_t fp = fingerprint(cfg, ctx);
  sampling::SamplerState resume_state, state;
  sampling::SamplerControl control;
  control.state = &state;
  if (opt.resume) {
    auto accept = [&](const std::string& payload) {
      std::string why;
      auto st = sampling::sampler_state_from_bytes(payload, &why);
      if (st) resume_state = std::move(*st);
      return why;
    };
    auto explain = [](uint64_t) { return std::string("config, --set or --seed changed"); };
    const LoadedCheckpoint c = checkpoint_file(opt).load(fp, accept, explain);
    if (!c.passed_over.empty() && ctx.writes())
      *ctx.log << "simulate: note: " << c.passed_over << "; resuming from " << c.path.filename().string() << "\n";
    control.resume = &resume_state;
  }
  auto& s = out.sampler;
  const double cpu0 = process_cpu_s();
  sampling::Dataset d = simulate(cfg, problem, cfg.simulate, ctx, &s, control);
  out.cpu_s = process_cpu_s() - cpu0;
  if (ctx.comm) ctx.comm->allreduce_sum(&out.cpu_s, 1);  // every rank's CPU time
  out.rows = int64_t(d.rows.size());
  if (!opt.dir) {
    if (s.interrupted) throw Interrupted(ctx.interrupted(), "simulate: rank " + std::to_string(ctx.rank()) + " interrupted");
    return out;
  }
  const io::RunDir& dir = *opt.dir;
  if (s.interrupted) save_interrupted(dir, opt, state, fp, s, d, ctx.interrupted());
  {  // A completed run supersedes what an interrupted one left.
    std::error_code ec;
    for (const auto& f : {opt.checkpoint, previous_checkpoint_path(opt.checkpoint), dir.file("dataset.partial.csv"),
                          dir.file("dataset.partial.meta.json")})
      std::filesystem::remove(f, ec);
  }
  check_finite(d);
  d.meta["config"] = cfg.name;
  d.meta["system"] = problem.sde.describe();
  d.meta["features"] = problem.features->describe();
  d.meta["cost"] = problem.cost.describe();
  d.meta["T"] = cfg.problem.T;
  d.meta["threads"] = ctx.threads;
  if (s.ranks > 1) d.meta["ranks"] = s.ranks;
  io::write_dataset_csv(dir.file("dataset.csv"), d);
  out.total_wall_s = clock.seconds();
  dir.write_resolved_config(cfg.resolved, opt.command, ctx.seed, ctx.threads);
  dir.write_json("metrics.json", io::to_json(out));
  return out;
}

io::SampleComplexitySummary sample_complexity(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                              const RunContext& ctx) {
  Stopwatch clock;
  const auto& sc = cfg.simulate.sample_complexity;
  io::SampleComplexitySummary out;
  out.t = sc.t;
  if (out.t < 0) {
    if (cfg.evaluate.test_t.empty())
      throw_input("simulate.sample_complexity.t", "no slice given and evaluate.test_t is empty");
    out.t = cfg.evaluate.test_t.front();
  }
  const double t = out.t;
  out.horizon = cfg.problem.kind == reduction::ProblemKind::value ? cfg.problem.T - t : t;
  out.modes = enum_name_list(sc.modes);
  out.seed = ctx.seed;
  auto truth = reference(cfg, problem.model(), {t});
  out.reference = truth->method();
  io::ExperimentConfig one = cfg;
  one.grid.t = {t};
  for (const auto& mode : sc.modes) {
    for (int64_t n : sc.paths) {
      sampling::SimulateOptions opt = cfg.simulate;
      opt.mode = mode;
      opt.paths = n;
      sampling::SamplerSummary s;
      sampling::Dataset d = simulate(one, problem, opt, ctx, &s);
      io::SampleComplexityPoint p{enum_name(mode), n, 0.0, 0.0, s.wall_s};
      for (const auto& r : d.rows) {
        const double ex = truth->value(Eigen::Map<const Eigen::VectorXd>(r.xi.data(), Eigen::Index(r.xi.size())), t);
        p.abs_err += std::abs(r.value - ex);
        p.pct_err += std::abs(r.value - ex) / std::abs(ex) * 100.0;
      }
      p.pct_err /= double(d.rows.size());
      p.abs_err /= double(d.rows.size());
      out.results.push_back(p);
    }
  }
  out.wall_s = clock.seconds();
  return out;
}

}  // namespace pirl::pipeline
