// `pirl suite` as a library call: every experiment of a suite file
// (io/suite.hpp), each in <out>/<id>/, and what the report shows of them.
//
// Every config (with its sets and variants) is validated before the first
// run, so a typo costs seconds. An experiment's command is "run" (the
// pipeline, which expands sweeps), "features" (feature learning, which does
// too) or "sample_complexity" (Monte Carlo error against the number of
// paths, without and with reduction, in <id>/mc_<mode>/, beside the PINN
// trained on reduced data at each path count, the config's sweep, in
// <id>/pinn/). Variants rerun the experiment's command (those of
// sample_complexity, the pipeline) in <id>/variant_<j>/. An entry with seeds
// runs its command once per seed in <id>/seed_<s>/ (its variants at the first
// seed only). A run that fails is recorded as failed and the suite goes on.
#pragma once
#include <array>
#include <filesystem>
#include <functional>
#include <optional>
#include <ostream>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/context.hpp"
#include "io/suite.hpp"
#include "io/summary.hpp"
#include "pipeline/features.hpp"
#include "pipeline/run.hpp"

namespace pirl::pipeline {

// One child run of the suite: a command on a config with assignments.
// The command a suite child runs: `pirl run`, `pirl features`, or
// `pirl simulate` (a sample_complexity's Monte Carlo).
enum class ChildCommand { run, features, simulate };
constexpr std::array<EnumName<ChildCommand>, 3> enum_names(ChildCommand) {
  return {{{ChildCommand::run, "run"}, {ChildCommand::features, "features"}, {ChildCommand::simulate, "simulate"}}};
}

struct SuiteChild {
  ChildCommand command = ChildCommand::run;
  std::filesystem::path config;   // the suite's folder / the entry's config
  std::vector<std::string> sets;  // the suite's --set, then the entry's, then the variant's
  std::filesystem::path out;      // its run directory
  uint64_t seed = 1;              // its --seed: the suite's, or one of a seeded entry's
};

struct SuiteOptions {
  std::filesystem::path out = std::filesystem::path("runs") / "suite";  // <out>/<id>/ per experiment
  std::vector<std::string> sets;      // --set: applied to every config, before the entry's own
  std::set<std::string> only;         // run only these ids (empty: every one)
  bool report_only = false;           // run nothing: show the earlier runs in `out`
  std::optional<std::string> device;  // --device: replaces every config's "device"
  bool force = false;                 // run a child even if its resource estimate exceeds the machine
  bool quiet = false;                 // no notices or estimates from the children
  std::ostream* log = &std::cerr;     // the suite's own progress lines (the children's go to ctx.log)

  // The caller's part of each child: what it prints, and how an interrupted
  // training resumes. Empty: nothing printed, RunOptions{&dir, command}.
  std::function<RunOptions(const SuiteChild&, const io::RunDir&)> run_options;
  // After a pipeline child's pipeline::run (the metrics.json it returned).
  std::function<void(const SuiteChild&, const io::Experiment&, const nlohmann::json&, const io::RunDir&)> run_done;
  // After a Monte Carlo child has written its records (plotted: whether
  // sample_complexity.png was drawn; why: why not).
  std::function<void(const SuiteChild&, const io::SampleComplexitySummary&, bool plotted, const std::string& why,
                     const io::RunDir&)>
      sample_complexity_done;
  // A "features" child: its FeaturesRunOptions (empty: the defaults), and
  // what is reported after its pipeline::learn_features (or, for a sweep,
  // learn_features_sweep).
  std::function<FeaturesRunOptions(const SuiteChild&)> features_options;
  std::function<void(const SuiteChild&, const io::FeaturesSummary&, const io::RunDir&)> features_done;
  std::function<void(const SuiteChild&, const io::Experiment&, const FeaturesSweepSummary&, const io::RunDir&)>
      features_sweep_done;
};

// Validates every selected experiment (InputError "suite experiment <id>
// (<config>): ..."), runs them in order and gathers, for the report, those
// run now and, with `only` or `report_only`, the earlier runs of the others
// in `out` (suite_entry.json or the earlier suite's metrics.json gives their
// wall time; incomplete ones are left out).
io::SuiteSummary run_suite(const io::SuiteSpec& suite, const RunContext& ctx, const SuiteOptions& opt);

}  // namespace pirl::pipeline
