// pirl features CONFIG [--resume] [--points N,N]: learns features ξ̂ = p_θ(x) with the
// autoencoder-like network (features/learn.hpp), exports the encoder as
// TorchScript (encoder.pt, usable as features.type = "torchscript"), and
// measures what it learned against the config's analytic features: the
// representation error, the reconstruction error of the cost, and the
// Assumption-1 spread computed by the reduce machinery on the learned map
// (pipeline/features.hpp).
#include <iomanip>
#include <iostream>
#include <set>
#include <sstream>

#include "app/commands.hpp"
#include "core/error.hpp"
#include "core/format.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "pipeline/features.hpp"

namespace pirl::app {

void add_features_options(cxxopts::Options& o) {
  o.add_options()("resume",
                  "continue from <out>/checkpoint.pt; for a sweep: keep the finished points, resume or run the others")(
      "points", "for a sweep: run only these points (1-based, comma-separated), e.g. to run them in parallel processes",
      cxxopts::value<std::vector<int>>());
}

pipeline::FeaturesRunOptions features_options(const CommandArgs& a, bool resume) {
  pipeline::FeaturesRunOptions opt;
  opt.resume = resume;
  opt.command = a.command;
  opt.resume_hint = a.command_line({"--resume"});
  opt.quiet = a.quiet;
  opt.check_resources = [&a](const io::ExperimentConfig& c) { a.check_resources(c); };
  opt.run_options = [&a](const io::RunDir& sub) { return run_options(a, &sub); };
  return opt;
}

void print_features(const io::FeaturesSummary& s, const std::string& dir) {
  const auto& o = s.options;
  std::cout << "representation error " << format_number(s.best.rep.pct) << "%, reconstruction error " << format_number(s.best.rec)
            << "%, Assumption-1 spread " << format_number(s.best.spread, 3) << " (train " << format_number(s.train_s, 3) << " s"
            << (o.restarts > 1 ? ", restart " + std::to_string(s.kept + 1) + " of " + std::to_string(o.restarts) + " kept"
                               : "")
            << ")\nwrote " << dir << "/{encoder.pt,metrics.json,report.md,...}\n";
}

void print_sweep(const io::Experiment& ex, const pipeline::FeaturesSweepSummary& s, const std::string& dir) {
  const double wall_s = s.wall_s;
  if (!s.compared) {
    std::cout << "features sweep " << ex.base.name << ": ran " << s.ran << " of " << ex.points.size() << " points, "
              << format_duration(wall_s) << "\nwrote " << dir << "/<point>/; gather every point with --resume\n";
    return;
  }
  std::cout << "features sweep " << ex.base.name << ": " << s.ran << " points, " << format_duration(wall_s)
            << (s.kept > 0 ? " (" + std::to_string(s.kept) + " kept)" : "") << "\nwrote " << dir
            << "/{sweep.csv,metrics.json,report.md,<point>/}\n";
}

int run_features(const CommandArgs& a) {
  io::Experiment ex = a.load_experiment();
  const bool resume = a.parsed && a.parsed->count("resume") > 0;
  std::set<size_t> only;
  if (a.parsed && a.parsed->count("points")) {
    if (!ex.is_sweep()) throw_input("--points", "selects points of a sweep, and this config is not a sweep");
    for (int k : (*a.parsed)["points"].as<std::vector<int>>()) {
      if (k < 1 || size_t(k) > ex.points.size())
        throw_input("--points", "no point " + std::to_string(k) + " (the sweep has points 1 to " +
                                    std::to_string(ex.points.size()) + ")");
      only.insert(size_t(k - 1));
    }
  }
  const auto opt = features_options(a, resume);
  if (ex.is_sweep()) {
    for (size_t i = 0; i < ex.points.size(); ++i)  // every point must fit before the first starts
      if (only.empty() || only.count(i)) a.check_resources(ex.points[i].config);
    const io::RunDir dir = a.run_dir(ex.base);
    const auto s = pipeline::learn_features_sweep(ex, dir, a.context(ex.base), opt, only);
    print_sweep(ex, s, dir.path().string());
    return 0;
  }
  a.check_resources(ex.base);
  const io::RunDir dir = a.run_dir(ex.base);
  print_features(pipeline::learn_features(ex.base, dir, a.context(ex.base), opt), dir.path().string());
  return 0;
}

}  // namespace pirl::app
