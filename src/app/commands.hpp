// The `pirl` subcommands. main.cpp parses the common flags; each command
// copies what it needs into library Options structs and calls the library.
#pragma once
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <cxxopts.hpp>

#include "core/context.hpp"
#include "io/config.hpp"
#include "io/variants.hpp"
#include "io/resources.hpp"
#include "io/run_dir.hpp"
#include "pipeline/features.hpp"
#include "pipeline/run.hpp"

namespace pirl::app {

struct CommandArgs {
  std::string command;
  std::string config_path;
  std::filesystem::path out;         // run directory (default runs/<name>/<command>)
  bool out_given = false;
  uint64_t seed = 1;
  int threads = 1;
  std::string device = "cpu";        // --device (validated), when given
  bool device_given = false;
  std::vector<std::string> sets;     // --set key.path=value
  bool quiet = false;
  bool force = false;
  const cxxopts::ParseResult* parsed = nullptr;  // command-specific flags
  std::ostream* log = nullptr;                   // notices and progress (the CLI's error stream)
  // The process group of a distributed run (RANK/WORLD_SIZE or --rank/--world-size), or null.
  std::shared_ptr<parallel::Communicator> comm;

  int rank() const { return comm ? comm->rank() : 0; }
  bool writes() const { return rank() == 0; }  // only rank 0 writes files and prints

  // The run context of a config from load() / load_experiment(): its device
  // is --device when given, else the config's "device" (validated by load),
  // else cpu.
  RunContext context(const io::ExperimentConfig& cfg) const;
  RunContext context() const;  // for commands without a config: --device or cpu
  io::ExperimentConfig load() const;  // config + overrides, validated (a sweep is dropped, with a notice)
  io::Experiment load_experiment() const;  // config + overrides + sweep points, all validated
  // The run directory for `cfg` (creates it).
  io::RunDir run_dir(const io::ExperimentConfig& cfg) const;
  // Its path, without creating it.
  std::filesystem::path run_dir_path(const io::ExperimentConfig& cfg) const;
  // This command line (config, --out, --seed, --threads, --set) plus `extra`,
  // shell-quoted: what to run to resume.
  std::string command_line(const std::vector<std::string>& extra = {}) const;
  // Estimates memory and time from the config (io/resources.hpp) and throws
  // InputError when the memory exceeds MemAvailable, unless --force; prints
  // the estimate when it is over a minute.
  void check_resources(const io::ExperimentConfig& cfg, io::ResourceOptions opt = {}) const;
};

struct Command {
  std::string name;
  std::string summary;
  bool needs_config = true;
  std::function<void(cxxopts::Options&)> add_options;  // may be empty
  std::function<int(const CommandArgs&)> run;
  bool distributed = false;  // runs on the ranks of a process group (WORLD_SIZE > 1)
};

const std::vector<Command>& all_commands();

// Individual commands (one file each).
int run_reduce(const CommandArgs& a);
int run_train(const CommandArgs& a);
void add_train_options(cxxopts::Options& o);
int run_predict(const CommandArgs& a);
void add_predict_options(cxxopts::Options& o);
int run_bench(const CommandArgs& a);
int run_simulate(const CommandArgs& a);
int run_reference(const CommandArgs& a);
int run_pipeline(const CommandArgs& a);
// The pipeline options of a run into `dir` for this command line: the
// resume hint of an interrupted training, and a line printed per finished
// run. `dir` is null on the ranks of a distributed run that write nothing.
pipeline::RunOptions run_options(const CommandArgs& a, const io::RunDir* dir);
int run_sample_complexity(const CommandArgs& a);
int run_suite(const CommandArgs& a);
void add_suite_options(cxxopts::Options& o);
int run_control(const CommandArgs& a);
int run_features(const CommandArgs& a);
// The feature-learning options of this command line, and the lines printed
// after a run and after a sweep (also for the suite's "features" entries).
pipeline::FeaturesRunOptions features_options(const CommandArgs& a, bool resume);
void print_features(const io::FeaturesSummary& s, const std::string& dir);
void print_sweep(const io::Experiment& ex, const pipeline::FeaturesSweepSummary& s, const std::string& dir);
void add_features_options(cxxopts::Options& o);
// pirl launch -n N -- <command> ...: parses its own arguments (argv[1] is "launch").
int run_launch(int argc, char** argv, std::ostream& err);
void add_control_options(cxxopts::Options& o);

}  // namespace pirl::app
