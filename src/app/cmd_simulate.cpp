// pirl simulate CONFIG: the Monte Carlo dataset (full-dimensional or reduced).
#include <sys/resource.h>

#include <cmath>
#include <cstring>
#include <cstdio>
#include <iostream>
#include <optional>

#include "app/commands.hpp"
#include "core/checked_file.hpp"
#include "core/error.hpp"
#include "core/interrupt.hpp"
#include "core/timer.hpp"
#include "io/dataset_csv.hpp"
#include "io/problem.hpp"
#include "reference/exact_solution.hpp"
#include "sampling/normals.hpp"
#include "io/plot.hpp"
#include "sampling/sampler.hpp"
#include "sampling/start_points.hpp"

namespace pirl::app {

namespace {

double process_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return double(u.ru_utime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec) + double(u.ru_stime.tv_sec) +
         1e-6 * double(u.ru_stime.tv_usec);
}

// The sampler state of an interrupted run, in a checked file
// (core/checked_file): "PIRLSIM1", the run's fingerprint (its resolved config
// and seed: a resume must be the same run), units, horizons, the done flags,
// then the units' moments.
std::string sampler_state_payload(const sampling::SamplerState& st, uint64_t fingerprint) {
  std::string p = "PIRLSIM1";
  auto put = [&](const void* v, size_t n) { p.append(static_cast<const char*>(v), n); };
  const int64_t units = st.units;
  const int32_t horizons = st.horizons;
  put(&fingerprint, 8);
  put(&units, 8);
  put(&horizons, 4);
  put(st.done.data(), st.done.size());
  put(st.moments.data(), st.moments.size() * sizeof(double));
  return p;
}

sampling::SamplerState sampler_state_from(const std::string& p, uint64_t fingerprint, const std::string& file) {
  sampling::SamplerState st;
  if (p.size() < 28 || p.compare(0, 8, "PIRLSIM1") != 0) throw InputError(file + ": not a pirl simulate checkpoint");
  uint64_t fp = 0;
  int64_t units = 0;
  int32_t horizons = 0;
  std::memcpy(&fp, p.data() + 8, 8);
  std::memcpy(&units, p.data() + 16, 8);
  std::memcpy(&horizons, p.data() + 24, 4);
  if (fp != fingerprint)
    throw InputError("--resume: " + file + " belongs to a different run (config, --set or --seed changed)");
  if (units < 0 || horizons < 0 || units > (int64_t(1) << 40) ||
      p.size() != 28 + size_t(units) + size_t(units) * size_t(horizons) * 4 * sizeof(double))
    throw InputError(file + ": inconsistent sizes");
  st.units = units;
  st.horizons = horizons;
  st.done.assign(p.begin() + 28, p.begin() + 28 + units);
  st.moments.resize(size_t(units) * size_t(horizons) * 4);
  std::memcpy(st.moments.data(), p.data() + 28 + units, st.moments.size() * sizeof(double));
  return st;
}

}  // namespace

// One Monte Carlo dataset for the config's grid (or explicit start states).
sampling::Dataset simulate_config(const io::ExperimentConfig& cfg, const io::Problem& problem,
                                  const sampling::SimulateOptions& opt, const RunContext& ctx,
                                  sampling::SamplerSummary* summary, const sampling::SamplerControl& control = {}) {
  auto xi = sampling::tensor_grid(cfg.grid.xi);
  if (opt.mode == sampling::SimulateOptions::Mode::full) {
    std::vector<Eigen::VectorXd> x0 = opt.states;
    if (x0.empty()) {
      sampling::check_feature_range(*problem.features, xi, "grid.xi");
      x0 = sampling::lift_starts(*problem.features, xi, opt.lift, opt.lift_state);
    }
    return sampling::simulate_full(problem.sde, *problem.features, problem.cost, cfg.problem.kind, cfg.problem.T,
                                   x0, cfg.grid.t, opt, ctx, summary, control);
  }
  sampling::check_feature_range(*problem.features, xi, "grid.xi");
  return sampling::simulate_reduced(problem.model(), cfg.problem.kind, cfg.problem.T, xi, cfg.grid.t, opt, ctx,
                                    summary, control);
}

// --sample-complexity: the paper's percentage error (mean |MC − exact| /
// |exact| · 100 over the slice's grid points) and absolute error against the
// exact reference, per mode and path count. Only the slice's horizon is
// simulated. Path sets are nested: the first N paths of a larger run are the
// N-path run (same seed, same streams) when N is a multiple of the block.
static int sample_complexity(const CommandArgs& a, const io::ExperimentConfig& cfg, const io::Problem& problem,
                             const io::RunDir& dir, const RunContext& ctx) {
  Stopwatch clock;
  const auto& sc = cfg.simulate.sample_complexity;
  double t = sc.t;
  if (t < 0) {
    if (cfg.evaluate.test_t.empty())
      throw_input("simulate.sample_complexity.t", "no slice given and evaluate.test_t is empty");
    t = cfg.evaluate.test_t.front();
  }
  auto truth = reference::make_exact_solution(problem.model(), cfg.problem.T, cfg.grid.xi, {t}, cfg.reference);
  auto xi = sampling::tensor_grid(cfg.grid.xi);
  std::string csv = "mode,n_paths,pct_err,abs_err\n";
  nlohmann::json results = nlohmann::json::array();
  for (const auto& mode : sc.modes) {
    for (int64_t n : sc.paths) {
      sampling::SimulateOptions opt = cfg.simulate;
      opt.mode = mode == "full" ? sampling::SimulateOptions::Mode::full : sampling::SimulateOptions::Mode::reduced;
      opt.paths = n;
      sampling::SamplerSummary s;
      io::ExperimentConfig one = cfg;
      one.grid.t = {t};
      sampling::Dataset d = simulate_config(one, problem, opt, ctx, &s);
      double pct = 0, abs_err = 0;
      for (const auto& r : d.rows) {
        const double ex = truth->value(Eigen::Map<const Eigen::VectorXd>(r.xi.data(), Eigen::Index(r.xi.size())), t);
        abs_err += std::abs(r.value - ex);
        pct += std::abs(r.value - ex) / std::abs(ex) * 100.0;
      }
      pct /= double(d.rows.size());
      abs_err /= double(d.rows.size());
      char line[160];
      std::snprintf(line, sizeof line, "%s,%lld,%.10g,%.10g\n", mode.c_str(), (long long)n, pct, abs_err);
      csv += line;
      std::printf("%-8s %8lld paths: %.4g %% error, abs %.4g (%.2f s)\n", mode.c_str(), (long long)n, pct, abs_err,
                  s.wall_s);
      results.push_back({{"mode", mode}, {"n_paths", n}, {"pct_err", pct}, {"abs_err", abs_err}, {"wall_s", s.wall_s}});
    }
  }
  dir.write_text("sample_complexity.csv", csv);
  io::PlotSpec spec;
  spec.title = cfg.name + ": Monte Carlo error vs samples at t = " + std::to_string(t).substr(0, 4);
  spec.xlabel = "paths per start point";
  spec.ylabel = "mean % error";
  spec.logx = spec.logy = true;
  for (const auto& mode : sc.modes) {
    io::Series s{mode == "full" ? "MC without reduction (full SDE)" : "MC with reduction", {}, {}, {},
                 "linespoints pt 7 lw 2"};
    for (const auto& r : results)
      if (r["mode"] == mode) {
        s.x.push_back(r["n_paths"].get<double>());
        s.y.push_back(r["pct_err"].get<double>());
      }
    spec.series.push_back(s);
  }
  std::string why;
  const bool plotted = io::render_png(spec, dir.file("sample_complexity.png"), &why);
  if (!plotted && !a.quiet) std::cerr << "sample_complexity.png not drawn: " << why << "\n";
  nlohmann::json m = {{"t", t}, {"horizon", cfg.problem.kind == reduction::ProblemKind::value ? cfg.problem.T - t : t},
                      {"reference", truth->method()}, {"results", results}, {"wall_s", clock.seconds()},
                      {"seed", ctx.seed}};
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  dir.write_json("metrics.json", m);
  std::cout << "wrote " << dir.path().string() << "/{sample_complexity.csv,metrics.json"
            << (plotted ? ",sample_complexity.png" : "") << "}\n";
  return 0;
}

int run_sample_complexity(const CommandArgs& a) {
  io::ExperimentConfig cfg = a.load();
  io::RunDir dir = a.run_dir(cfg);
  RunContext ctx = a.context(cfg);
  io::Problem problem = io::build_problem(cfg, ctx);
  return sample_complexity(a, cfg, problem, dir, ctx);
}

int run_simulate(const CommandArgs& a) {
  Stopwatch clock;
  io::ExperimentConfig cfg = a.load();
  {
    io::ResourceOptions ro;
    ro.sample_complexity = a.parsed && a.parsed->count("sample-complexity");
    a.check_resources(cfg, ro);
  }
  const bool sc = a.parsed && a.parsed->count("sample-complexity");
  if (sc && a.comm)
    throw InputError("--sample-complexity runs in one process (WORLD_SIZE = " + std::to_string(a.comm->size()) + ")");
  // Only rank 0 of a distributed run writes (and creates) the run directory;
  // the others compute their share of the units and stop after the exchange.
  const std::filesystem::path dir_path = a.run_dir_path(cfg);
  std::optional<io::RunDir> dir_holder;
  if (a.writes()) dir_holder.emplace(a.run_dir(cfg));
  RunContext ctx = a.context(cfg);
  const auto& opt = cfg.simulate;
  io::Problem problem = io::build_problem(cfg, ctx);
  if (opt.mode == sampling::SimulateOptions::Mode::reduced && !problem.model().exact && a.writes())
    std::cerr << "pirl simulate: note: Assumption 1 does not hold within tolerance; the reduced process is "
                 "an approximation (see pirl reduce)\n";

  if (sc) return sample_complexity(a, cfg, problem, *dir_holder, ctx);

  // The generator's own throughput on one core, measured in this run, so
  // that the sampler's normals/s per core can be read against it.
  const double rng_raw = a.writes() ? sampling::measure_normal_throughput(size_t(1) << 24) : 0.0;

  // Interruption and resume: an interrupted run saves its finished work units
  // (simulate.checkpoint) and the statistics so far (dataset.partial.csv).
  const auto ckpt = dir_path / "simulate.checkpoint";
  const uint64_t fingerprint = [&] {
    const std::string id = cfg.resolved.dump() + "|seed=" + std::to_string(ctx.seed);
    return fnv1a64(id.data(), id.size());
  }();
  sampling::SamplerState resume_state, state;
  sampling::SamplerControl control;
  control.state = &state;
  if (a.parsed && a.parsed->count("resume")) {
    std::string why;
    auto payload = read_checked_file(ckpt, &why);
    if (!payload) throw InputError("--resume: " + ckpt.string() + ": " + why + " (nothing to resume; run without --resume)");
    resume_state = sampler_state_from(*payload, fingerprint, ckpt.string());
    control.resume = &resume_state;
  }

  sampling::SamplerSummary s;
  const double cpu0 = process_cpu_s();
  sampling::Dataset d = simulate_config(cfg, problem, opt, ctx, &s, control);
  double cpu_s = process_cpu_s() - cpu0;
  if (a.comm) a.comm->allreduce_sum(&cpu_s, 1);  // every rank's CPU time
  if (!a.writes()) {
    if (s.interrupted) throw Interrupted(ctx.interrupted(), "simulate: rank " + std::to_string(a.rank()) + " interrupted");
    return 0;
  }
  const io::RunDir& dir = *dir_holder;
  if (s.interrupted) {
    const int sig = ctx.interrupted();
    write_checked_file(ckpt, sampler_state_payload(state, fingerprint));
    d.meta["partial"] = {{"units_done", s.units_done}, {"units", s.units}};
    io::write_dataset_csv(dir.file("dataset.partial.csv"), d);
    throw Interrupted(sig, "simulate: interrupted by " + signal_name(sig) + " after " + std::to_string(s.units_done) +
                               " of " + std::to_string(s.units) + " work units; partial statistics (" +
                               std::to_string(d.rows.size()) + " rows, n_paths per row): " +
                               dir.file("dataset.partial.csv").string() + "; state: " + ckpt.string() +
                               "\nresume with: " + a.command_line({"--resume"}));
  }
  {  // A completed run supersedes what an interrupted one left.
    std::error_code ec;
    for (const char* f : {"simulate.checkpoint", "dataset.partial.csv", "dataset.partial.meta.json"})
      std::filesystem::remove(dir.file(f), ec);
  }
  for (size_t i = 0; i < d.rows.size(); ++i) {
    const auto& r = d.rows[i];
    if (!std::isfinite(r.value) || !std::isfinite(r.stderr_value) || !std::isfinite(r.log_value) ||
        !std::isfinite(r.stderr_log))
      throw RuntimeFailure("simulate: non-finite estimate in row " + std::to_string(i + 1) + " (t = " +
                           std::to_string(r.t) + ")");
  }

  d.meta["config"] = cfg.name;
  d.meta["system"] = problem.sde.describe();
  d.meta["features"] = problem.features->describe();
  d.meta["cost"] = problem.cost.describe();
  d.meta["T"] = cfg.problem.T;
  d.meta["threads"] = ctx.threads;
  if (s.ranks > 1) d.meta["ranks"] = s.ranks;
  io::write_dataset_csv(dir.file("dataset.csv"), d);

  const double per_core = s.normals_per_s / double(std::max(1, ctx.threads * s.ranks));
  nlohmann::json m = {{"paths", s.paths},
                      {"paths_per_start", s.paths_per_start},
                      {"starts", s.starts},
                      {"rows", d.rows.size()},
                      {"horizons", s.horizons},
                      {"steps_per_path", s.steps},
                      {"dt_sim", s.dt_sim},
                      {"sampler", s.sampler},
                      {"estimator", s.estimator},
                      {"seed", s.seed},
                      {"threads", s.threads},
                      {"ranks", s.ranks},
                      {"wall_s", s.wall_s},
                      {"cpu_s", cpu_s},
                      {"total_wall_s", clock.seconds()},
                      {"paths_per_s", s.paths_per_s},
                      {"normals", s.normals},
                      {"normals_per_s", s.normals_per_s},
                      {"normals_per_s_per_core", per_core},
                      {"normals_per_cpu_s", cpu_s > 0 ? double(s.normals) / cpu_s : 0.0},
                      {"rng_raw_normals_per_s", rng_raw},
                      {"rng_fraction", rng_raw > 0 ? per_core / rng_raw : 0.0}};
  m["total_wall_s"] = clock.seconds();
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  dir.write_json("metrics.json", m);

  std::printf("%s: %s MC, %lld start points x %lld paths, %lld steps of dt_sim = %g, %zu rows\n", cfg.name.c_str(),
              s.sampler.c_str(), (long long)s.starts, (long long)s.paths_per_start, (long long)s.steps, s.dt_sim,
              d.rows.size());
  if (s.ranks > 1) std::printf("%d ranks x %d threads (cpu: all ranks)\n", s.ranks, s.threads);
  std::printf("wall %.3f s (cpu %.3f s), %.4g paths/s, %.4g normals/s = %.4g per core (raw generator %.4g "
              "per core, ratio %.2f)\n",
              s.wall_s, cpu_s, s.paths_per_s, s.normals_per_s, per_core, rng_raw, rng_raw > 0 ? per_core / rng_raw : 0.0);
  std::cout << "wrote " << dir.path().string() << "/{dataset.csv,dataset.meta.json,metrics.json}\n";
  return 0;
}

}  // namespace pirl::app
