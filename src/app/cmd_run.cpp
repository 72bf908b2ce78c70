// pirl run CONFIG: the whole pipeline of an experiment (pipeline/run.hpp),
// or of every point of its sweep.
#include <cmath>
#include <cstdio>
#include <iostream>
#include <optional>

#include "app/commands.hpp"
#include "core/progress.hpp"
#include "pipeline/run.hpp"

namespace pirl::app {

// One finished run's line (each point of a sweep has one).
namespace {

void print_run(const io::ExperimentConfig& cfg, const nlohmann::json& m, const std::filesystem::path& dir) {
  std::printf("%s: test %s pct_err %.3f%%, abs_err %.3g (MC %.3f%%); exact=%s; %s\n", cfg.name.c_str(),
              cfg.problem.kind == reduction::ProblemKind::safety ? "F" : "phi", m["test"]["pct_err"].get<double>(),
              m["test"]["abs_err"].get<double>(),
              m["mc"].contains("test") ? m["mc"]["test"]["pct_err"].get<double>() : NAN,
              m["exact"].get<bool>() ? "true" : "false", format_duration(m["wall_s"].get<double>()).c_str());
  std::cout << "wrote " << dir.string() << "/{report.md,metrics.json,model.pt,dataset.csv,reference.csv,*.png}\n";
}

}  // namespace

pipeline::RunOptions run_options(const CommandArgs& a, const io::RunDir* dir) {
  pipeline::RunOptions opt;
  opt.dir = dir;
  opt.command = a.command;
  opt.on_done = print_run;
  // `pirl run` does not resume; the training it ran can be continued alone.
  opt.resume_hint = [a](const io::ExperimentConfig& cfg, const std::filesystem::path& path) {
    CommandArgs t = a;
    t.command = "train";
    t.out = path;
    t.out_given = true;
    std::string point;
    if (cfg.resolved.contains("sweep_point"))
      point = " (this is sweep point " + cfg.resolved["sweep_point"].get<std::string>() +
              ": add its assignments as --set key=value)";
    return "\n`pirl run` does not resume; to continue the training: " +
           t.command_line({"--data", (path / "dataset.csv").string(), "--resume"}) + point;
  };
  return opt;
}

int run_pipeline(const CommandArgs& a) {
  io::Experiment ex = a.load_experiment();
  // Every run of a sweep must fit: check them all before the first starts.
  if (ex.is_sweep())
    for (const auto& p : ex.points) a.check_resources(p.config);
  else
    a.check_resources(ex.base);
  // A distributed run (pirl launch -n N -- run): every rank samples its share
  // of the paths and trains on its shard of the points; rank 0 alone creates
  // and writes the run directory.
  std::optional<io::RunDir> dir;
  if (a.writes()) dir.emplace(a.run_dir(ex.base));
  const nlohmann::json m = pipeline::run(ex, a.context(ex.base), run_options(a, dir ? &*dir : nullptr));
  if (ex.is_sweep() && dir) {
    std::cout << "sweep " << ex.base.name << ": " << m["points"].size() << " points, "
              << format_duration(m["wall_s"].get<double>()) << "\nwrote " << dir->path().string()
              << "/{sweep.csv,metrics.json,report.md,sweep_*.png,<point>/}\n";
  }
  return 0;
}

}  // namespace pirl::app
