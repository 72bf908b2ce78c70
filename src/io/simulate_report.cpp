#include "io/simulate_report.hpp"

#include <algorithm>
#include <cstdio>

#include "io/plot.hpp"

namespace pirl::io {

nlohmann::json to_json(const SimulateRunSummary& r) {
  const auto& s = r.sampler;
  const double per_core = s.normals_per_s / double(std::max(1, r.threads * s.ranks));
  return {{"paths", s.paths},
          {"paths_per_start", s.paths_per_start},
          {"starts", s.starts},
          {"rows", r.rows},
          {"horizons", s.horizons},
          {"steps_per_path", s.steps},
          {"dt_sim", s.dt_sim},
          {"sampler", s.sampler},
          {"estimator", s.estimator},
          {"seed", s.seed},
          {"threads", s.threads},
          {"ranks", s.ranks},
          {"wall_s", s.wall_s},
          {"cpu_s", r.cpu_s},
          {"total_wall_s", r.total_wall_s},
          {"paths_per_s", s.paths_per_s},
          {"normals", s.normals},
          {"normals_per_s", s.normals_per_s},
          {"normals_per_s_per_core", per_core},
          {"normals_per_cpu_s", r.cpu_s > 0 ? double(s.normals) / r.cpu_s : 0.0},
          {"rng_raw_normals_per_s", r.rng_raw_normals_per_s},
          {"rng_fraction", r.rng_raw_normals_per_s > 0 ? per_core / r.rng_raw_normals_per_s : 0.0}};
}

bool write_sample_complexity(const RunDir& dir, const ExperimentConfig& cfg, const SampleComplexitySummary& s,
                             std::string* why) {
  std::string csv = "mode,n_paths,pct_err,abs_err\n";
  nlohmann::json results = nlohmann::json::array();
  for (const auto& p : s.results) {
    char line[160];
    std::snprintf(line, sizeof line, "%s,%lld,%.10g,%.10g\n", p.mode.c_str(), (long long)p.n_paths, p.pct_err,
                  p.abs_err);
    csv += line;
    results.push_back(
        {{"mode", p.mode}, {"n_paths", p.n_paths}, {"pct_err", p.pct_err}, {"abs_err", p.abs_err}, {"wall_s", p.wall_s}});
  }
  dir.write_text("sample_complexity.csv", csv);
  PlotSpec spec;
  spec.title = cfg.name + ": Monte Carlo error vs samples at t = " + std::to_string(s.t).substr(0, 4);
  spec.xlabel = "paths per start point";
  spec.ylabel = "mean % error";
  spec.logx = spec.logy = true;
  for (const auto& mode : s.modes) {
    Series line{mode == "full" ? "MC without reduction (full SDE)" : "MC with reduction", {}, {}, {},
                "linespoints pt 7 lw 2"};
    for (const auto& p : s.results)
      if (p.mode == mode) {
        line.x.push_back(double(p.n_paths));
        line.y.push_back(p.pct_err);
      }
    spec.series.push_back(line);
  }
  const bool plotted = render_png(spec, dir.file("sample_complexity.png"), why);
  dir.write_json("metrics.json", {{"t", s.t},
                                  {"horizon", s.horizon},
                                  {"reference", s.reference},
                                  {"results", results},
                                  {"wall_s", s.wall_s},
                                  {"seed", s.seed}});
  return plotted;
}

}  // namespace pirl::io
