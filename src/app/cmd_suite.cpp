// pirl suite SUITE.json: every experiment of the paper (pipeline/suite.hpp), then REPORT.md with the
// paper's numbers beside ours (io/suite_report.hpp). A failed run is reported and the suite goes on; exit 1.
#include <cstdio>
#include <iostream>
#include <sstream>

#include "app/commands.hpp"
#include "core/error.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "io/json_reader.hpp"
#include "io/suite.hpp"
#include "io/suite_report.hpp"
#include "pipeline/suite.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pirl::app {

namespace {

// The command line a child would have had: this one's, on its config and
// into its folder, with its assignments after ours.
CommandArgs child_args(const CommandArgs& a, const pipeline::SuiteChild& child) {
  CommandArgs c = a;
  c.command = enum_name(child.command);
  c.config_path = child.config.string();
  c.out = child.out;
  c.out_given = true;
  c.parsed = nullptr;
  c.sets = child.sets;
  c.seed = child.seed;
  return c;
}

// What each child prints: the lines of `pirl run`, `pirl simulate
// --sample-complexity` and `pirl features` on their own.
void add_child_hooks(const CommandArgs& a, pipeline::SuiteOptions& opt) {
  opt.run_options = [a](const pipeline::SuiteChild& c, const io::RunDir& dir) {
    return run_options(child_args(a, c), &dir);
  };
  opt.run_done = [](const pipeline::SuiteChild&, const io::Experiment& ex, const json& m, const io::RunDir& dir) {
    if (!ex.is_sweep()) return;
    std::cout << "sweep " << ex.base.name << ": " << m["points"].size() << " points, "
              << format_duration(m["wall_s"].get<double>()) << "\nwrote " << dir.path().string()
              << "/{sweep.csv,metrics.json,report.md,sweep_*.png,<point>/}\n";
  };
  const bool quiet = a.quiet;
  opt.sample_complexity_done = [quiet](const pipeline::SuiteChild&, const io::SampleComplexitySummary& s,
                                       bool plotted, const std::string& why, const io::RunDir& dir) {
    for (const auto& p : s.results)
      std::printf("%-8s %8lld paths: %.4g %% error, abs %.4g (%.2f s)\n", p.mode.c_str(), (long long)p.n_paths,
                  p.pct_err, p.abs_err, p.wall_s);
    if (!plotted && !quiet) std::cerr << "sample_complexity.png not drawn: " << why << "\n";
    std::cout << "wrote " << dir.path().string() << "/{sample_complexity.csv,metrics.json"
              << (plotted ? ",sample_complexity.png" : "") << "}\n";
  };
  opt.features_options = [a](const pipeline::SuiteChild& c) {
    // The child's own command line: its resume hint, its checks and runs.
    auto child = std::make_shared<CommandArgs>(child_args(a, c));
    auto o = features_options(*child, false);
    o.check_resources = [child](const io::ExperimentConfig& cfg) { child->check_resources(cfg); };
    o.run_options = [child](const io::RunDir& sub) { return run_options(*child, &sub); };
    return o;
  };
  opt.features_done = [](const pipeline::SuiteChild&, const io::FeaturesSummary& s, const io::RunDir& dir) {
    print_features(s, dir.path().string());
  };
  opt.features_sweep_done = [](const pipeline::SuiteChild&, const io::Experiment& ex,
                               const pipeline::FeaturesSweepSummary& s, const io::RunDir& dir) {
    print_sweep(ex, s, dir.path().string());
  };
}

}  // namespace

void add_suite_options(cxxopts::Options& o) {
  o.add_options()("only", "run only these experiment ids (comma-separated)", cxxopts::value<std::string>())(
      "report", "write the report here (default: the suite's \"report\" beside the suite file at full scale, "
                "else OUT/REPORT.md)",
      cxxopts::value<std::string>())(
      "report-only", "run nothing: rebuild the report from the earlier runs in the output folder");
}

int run_suite(const CommandArgs& a) {
  Stopwatch total;
  const io::SuiteSpec suite = io::parse_suite(a.config_path);
  const bool full_scale = io::suite_full_scale(a.sets);
  pipeline::SuiteOptions opt;
  if (a.parsed && a.parsed->count("only")) {
    std::stringstream ss((*a.parsed)["only"].as<std::string>());
    std::string id;
    while (std::getline(ss, id, ',')) {
      bool found = false;
      for (const auto& e : suite.entries) found |= e.id == id;
      if (!found) throw_input("--only", "no experiment with id " + io::show(json(id)));
      opt.only.insert(id);
    }
  }
  if (a.out_given) opt.out = a.out;
  fs::path report = full_scale ? suite.dir / suite.report : opt.out / "REPORT.md";
  if (a.parsed && a.parsed->count("report")) report = (*a.parsed)["report"].as<std::string>();
  opt.report_only = a.parsed && a.parsed->count("report-only");
  opt.sets = a.sets;
  if (a.device_given) opt.device = a.device;
  opt.force = a.force;
  opt.quiet = a.quiet;
  add_child_hooks(a, opt);

  const io::SuiteSummary s = pipeline::run_suite(suite, a.context(), opt);
  io::write_suite_report(suite, s, report, {a.config_path, a.threads, a.seed, &total});
  std::cout << "suite: " << s.ran - s.failed << "/" << s.ran << " experiments ok, " << format_duration(total.seconds())
            << "\nwrote " << report.string() << " and " << s.out.string() << "/\n";
  if (s.failed) throw RuntimeFailure(std::to_string(s.failed) + " experiment(s) failed (see the report)");
  return 0;
}

}  // namespace pirl::app
