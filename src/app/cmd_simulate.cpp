// pirl simulate CONFIG: the Monte Carlo dataset (full-dimensional or reduced),
// or with --sample-complexity the error against the number of paths.
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <optional>

#include "app/commands.hpp"
#include "core/error.hpp"
#include "io/simulate_report.hpp"
#include "pipeline/simulate.hpp"
#include "pipeline/stages.hpp"

namespace pirl::app {

int run_sample_complexity(const CommandArgs& a) {
  io::ExperimentConfig cfg = a.load();
  io::RunDir dir = a.run_dir(cfg);
  RunContext ctx = a.context(cfg);
  const io::Problem problem = pipeline::reduce(cfg, ctx);
  const auto s = pipeline::sample_complexity(cfg, problem, ctx);
  for (const auto& p : s.results)
    std::printf("%-8s %8lld paths: %.4g %% error, abs %.4g (%.2f s)\n", p.mode.c_str(), (long long)p.n_paths,
                p.pct_err, p.abs_err, p.wall_s);
  std::string why;
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  const bool plotted = io::write_sample_complexity(dir, cfg, s, &why);
  if (!plotted && !a.quiet) std::cerr << "sample_complexity.png not drawn: " << why << "\n";
  std::cout << "wrote " << dir.path().string() << "/{sample_complexity.csv,metrics.json"
            << (plotted ? ",sample_complexity.png" : "") << "}\n";
  return 0;
}

int run_simulate(const CommandArgs& a) {
  const bool sc = a.parsed && a.parsed->count("sample-complexity");
  io::ExperimentConfig cfg = a.load();
  {
    io::ResourceOptions ro;
    ro.sample_complexity = sc;
    a.check_resources(cfg, ro);
  }
  if (sc && a.comm)
    throw InputError("--sample-complexity runs in one process (WORLD_SIZE = " + std::to_string(a.comm->size()) + ")");
  if (sc) return run_sample_complexity(a);
  // Only rank 0 of a distributed run writes (and creates) the run directory;
  // the others compute their share of the units and stop after the exchange.
  std::optional<io::RunDir> dir;
  if (a.writes()) dir.emplace(a.run_dir(cfg));
  pipeline::SimulateRunOptions opt;
  opt.dir = dir ? &*dir : nullptr;
  opt.checkpoint = a.run_dir_path(cfg) / "simulate.checkpoint";
  opt.resume = a.parsed && a.parsed->count("resume");
  opt.resume_hint = "resume with: " + a.command_line({"--resume"});
  opt.command = a.command;
  const auto r = pipeline::simulate_run(cfg, a.context(cfg), opt);
  if (!a.writes()) return 0;

  const auto& s = r.sampler;
  const double per_core = s.normals_per_s / double(std::max(1, a.threads * s.ranks));
  const double raw = r.rng_raw_normals_per_s;
  std::printf("%s: %s MC, %lld start points x %lld paths, %lld steps of dt_sim = %g, %lld rows\n", cfg.name.c_str(),
              s.sampler.c_str(), (long long)s.starts, (long long)s.paths_per_start, (long long)s.steps, s.dt_sim,
              (long long)r.rows);
  if (s.ranks > 1) std::printf("%d ranks x %d threads (cpu: all ranks)\n", s.ranks, s.threads);
  std::printf("wall %.3f s (cpu %.3f s), %.4g paths/s, %.4g normals/s = %.4g per core (raw generator %.4g "
              "per core, ratio %.2f)\n",
              s.wall_s, r.cpu_s, s.paths_per_s, s.normals_per_s, per_core, raw, raw > 0 ? per_core / raw : 0.0);
  std::cout << "wrote " << dir->path().string() << "/{dataset.csv,dataset.meta.json,metrics.json}\n";
  return 0;
}

}  // namespace pirl::app
