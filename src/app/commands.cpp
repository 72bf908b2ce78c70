#include "app/commands.hpp"

#include <iostream>
#include <optional>

#include "core/interrupt.hpp"
#include "io/preflight.hpp"

namespace pirl::app {

namespace {

// The log of the ranks of a distributed run other than 0: it discards, so
// that the job's lines are printed once, by rank 0.
std::ostream& discarding_log() {
  static std::ostream discard(nullptr);
  return discard;
}

}  // namespace

RunContext CommandArgs::context() const {
  RunContext ctx;
  ctx.threads = threads;
  ctx.seed = seed;
  ctx.device = device;
  ctx.progress = !quiet && writes();
  ctx.comm = comm.get();
  ctx.interrupt = &interrupt_flag();
  if (log) ctx.log = log;
  if (!writes()) ctx.log = &discarding_log();
  return ctx;
}

RunContext CommandArgs::context(const io::ExperimentConfig& cfg) const {
  RunContext ctx = context();
  ctx.device = cfg.device;  // load() validated it, or put --device in its place
  return ctx;
}

io::Experiment CommandArgs::load_experiment() const {
  io::Experiment ex = io::load_experiment(config_path, sets);
  io::use_device(ex, device_given ? std::optional<std::string>(device) : std::nullopt);
  return ex;
}

io::ExperimentConfig CommandArgs::load() const {
  return io::single_config(load_experiment(), command, quiet, log ? *log : std::cerr);
}

std::filesystem::path CommandArgs::run_dir_path(const io::ExperimentConfig& cfg) const {
  return out_given ? out : std::filesystem::path("runs") / cfg.name / command;
}

std::string CommandArgs::command_line(const std::vector<std::string>& extra) const {
  auto q = [](const std::string& s) {
    if (s.find_first_of(" \t'\"$\\;&|<>()*?[]{}") == std::string::npos && !s.empty()) return s;
    std::string r = "'";
    for (char c : s) r += c == '\'' ? std::string("'\\''") : std::string(1, c);
    return r + "'";
  };
  // A distributed run resumes as one: the same number of ranks.
  std::string s = (comm ? "pirl launch -n " + std::to_string(comm->size()) + " -- " : std::string("pirl ")) + command +
                  " " + q(config_path);
  if (out_given) s += " --out " + q(out.string());
  if (seed != 1) s += " --seed " + std::to_string(seed);
  if (threads != 1) s += " --threads " + std::to_string(threads);
  if (device_given) s += " --device " + device;
  for (const auto& a : sets) s += " --set " + q(a);
  for (const auto& e : extra) s += " " + q(e);
  return s;
}

void CommandArgs::check_resources(const io::ExperimentConfig& cfg, io::ResourceOptions opt) const {
  opt.command = command;
  opt.threads = threads;
  io::check_resources_or_throw(cfg, opt, force, quiet, log ? *log : std::cerr);
}

io::RunDir CommandArgs::run_dir(const io::ExperimentConfig& cfg) const {
  if (out_given) return io::RunDir(out);
  return io::RunDir(std::filesystem::path("runs") / cfg.name / command);
}

const std::vector<Command>& all_commands() {
  static const std::vector<Command> commands = {
      {"launch", "N local ranks of a distributed job: pirl launch -n N -- <command> ... (e.g. -- simulate C.json)",
       false, {}, nullptr},
      {"run", "the whole pipeline: reduce, reference, simulate, train, evaluate, plots, report.md", true, {},
       run_pipeline, true},
      {"reduce", "comparison-theorem reduction: alpha/beta of each feature, Assumption-1 check", true, {},
       run_reduce},
      {"bench", "time a PINN training step: autograd jet vs fused jet, side by side", true, {}, run_bench},
      {"simulate", "Monte Carlo dataset (full-dimensional or reduced): value phi/V or safety F with standard errors",
       true,
       [](cxxopts::Options& o) {
         o.add_options()("sample-complexity", "error vs number of paths against the exact reference")(
             "resume", "continue an interrupted run from <out>/simulate.checkpoint (ends bit-identical)");
       },
       run_simulate, true},
      {"reference", "exact values: Riccati (linear-quadratic) or finite differences on the config's grid", true, {},
       run_reference},
      {"train", "PINN: fit data + feature-space PDE residual, evaluate vs the exact reference, export model.pt",
       true, add_train_options, run_train, true},
      {"suite", "every experiment of the paper (suite JSON), then REPORT.md: the paper's numbers beside ours", true,
       add_suite_options, run_suite},
      {"control", "closed loop: PINN controller vs exact LQ and zero control (common noise), IS refinement of u*",
       true, add_control_options, run_control, true},
      {"features", "autoencoder: learn features p(x) that reconstruct the cost and satisfy Assumption 1; encoder.pt",
       true, add_features_options, run_features},
      {"predict", "evaluate an exported model.pt at the points of a CSV (pirl predict MODEL.pt --points P.csv)",
       false, add_predict_options, run_predict},
  };
  return commands;
}

}  // namespace pirl::app
