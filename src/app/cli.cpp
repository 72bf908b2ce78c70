// pirl <command> CONFIG.json [--out DIR] [--seed N] [--threads N] [--set key.path=value]...
// The command line itself lives in cli.cpp (run_cli), shared with the tests.
#include <iostream>
#include <string>

#include <torch/torch.h>

#include "app/cli.hpp"
#include "io/device_spelling.hpp"
#include "app/commands.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/printable.hpp"
#include "core/threads.hpp"
#include "models/jet.hpp"
#include "parallel/options.hpp"

namespace {

void print_usage(std::ostream& out) {
  out << "pirl " << PIRL_VERSION
      << ": physics-informed value functions and safety probabilities\n\n"
         "usage: pirl <command> CONFIG.json [--out DIR] [--seed N] [--threads N] [--device cpu|cuda[:i]]\n"
         "                                  [--set key.path=value]...\n"
         "                                  [--rank R --world-size N (--master-addr A --master-port P | --rendezvous FILE)]\n"
         "       pirl launch -n N -- <command> CONFIG.json ...\n\n"
         "commands:\n";
  for (const auto& c : pirl::app::all_commands()) {
    out << "  " << c.name << std::string(c.name.size() < 10 ? 10 - c.name.size() : 1, ' ') << c.summary
        << "\n";
  }
  out << "\n'pirl <command> --help' describes a command's flags.\n"
         "exit codes: 0 success, 1 runtime failure, 2 invalid input\n";
}

}  // namespace

namespace pirl::app {

int run_cli(int argc, char** argv, std::ostream& err) {
  using pirl::app::CommandArgs;
  if (argc < 2) {
    print_usage(err);
    return 2;
  }
  std::string name = argv[1];
  if (name == "--help" || name == "-h" || name == "help") {
    print_usage(std::cout);
    return 0;
  }
  if (name == "--version") {
    std::cout << "pirl " << PIRL_VERSION << "\n";
    return 0;
  }
  const pirl::app::Command* cmd = nullptr;
  for (const auto& c : pirl::app::all_commands())
    if (c.name == name) cmd = &c;
  if (cmd && !cmd->run) return run_launch(argc, argv, err);
  if (!cmd) {
    err << "pirl: unknown command '" << pirl::printable(name) << "'\n\n";
    print_usage(err);
    return 2;
  }

  try {
    cxxopts::Options options("pirl " + name, cmd->summary);
    options.positional_help(cmd->needs_config ? "CONFIG.json" : "");
    options.add_options()
        ("o,out", "run directory (default runs/<name>/<command>)", cxxopts::value<std::string>())
        ("seed", "base random seed", cxxopts::value<uint64_t>()->default_value("1"))
        ("threads", "worker threads", cxxopts::value<int>()->default_value("1"))
        ("device", "tensor device: cpu, cuda or cuda:<index> (default: the config's \"device\", else cpu)", cxxopts::value<std::string>())
        ("set", "override a config value: key.path=value (repeatable; the value is JSON or a string)",
         cxxopts::value<std::string>())
        ("q,quiet", "no progress lines")
        ("force", "run even if the resource estimate exceeds this machine")
        ("rank", "this process's rank in a distributed job (env RANK)", cxxopts::value<std::string>())
        ("world-size", "processes in the job (env WORLD_SIZE; 1 = single process)", cxxopts::value<std::string>())
        ("master-addr", "rank 0's TCPStore address (env MASTER_ADDR)", cxxopts::value<std::string>())
        ("master-port", "rank 0's TCPStore port (env MASTER_PORT)", cxxopts::value<std::string>())
        ("rendezvous", "file rendezvous shared by the ranks, instead of addr/port (env PIRL_RENDEZVOUS)",
         cxxopts::value<std::string>())
        ("h,help", "show this help")
        ("config", "experiment config (JSON)", cxxopts::value<std::string>());
    if (cmd->add_options) cmd->add_options(options);
    options.parse_positional({"config"});
    // --set values are JSON and may contain commas, which cxxopts would split
    // as a vector; collect them here and hand the rest to cxxopts.
    std::vector<std::string> sets;
    std::vector<char*> rest = {argv[1]};
    for (int i = 2; i < argc; ++i) {
      std::string arg = argv[i];
      if (arg == "--set") {
        if (i + 1 >= argc) throw pirl::InputError("--set: expected key.path=value");
        sets.push_back(argv[++i]);
      } else if (arg.rfind("--set=", 0) == 0) {
        sets.push_back(arg.substr(6));
      } else {
        rest.push_back(argv[i]);
      }
    }
    int rest_argc = int(rest.size());
    auto parsed = options.parse(rest_argc, rest.data());
    if (parsed.count("help")) {
      std::cout << options.help() << "\n";
      return 0;
    }
    CommandArgs a;
    a.command = name;
    a.parsed = &parsed;
    if (cmd->needs_config) {
      if (!parsed.count("config")) throw pirl::InputError("missing CONFIG.json (see 'pirl " + name + " --help')");
      a.config_path = parsed["config"].as<std::string>();
    }
    if (parsed.count("out")) {
      a.out = parsed["out"].as<std::string>();
      a.out_given = true;
    }
    a.seed = parsed["seed"].as<uint64_t>();
    a.threads = parsed["threads"].as<int>();
    if (a.threads < 1 || a.threads > 1024) throw pirl::InputError("--threads: expected 1..1024, got " + std::to_string(a.threads));
    if (parsed.count("device")) {
      a.device = parsed["device"].as<std::string>();
      a.device_given = true;
      io::validate_device(a.device, "--device");
    }
    a.sets = sets;
    pirl::models::jet_isa_selected();  // a bad PIRL_JET_ISA fails here, before any work
    a.quiet = parsed.count("quiet") > 0;
    a.force = parsed.count("force") > 0;
    a.log = &err;
    {  // Distributed runs (torchrun's variables or the flags); a single process creates nothing.
      parallel::ParallelSettings flags;
      auto flag = [&](const char* key, std::string& to) {
        if (parsed.count(key)) to = parsed[key].as<std::string>();
      };
      flag("rank", flags.rank);
      flag("world-size", flags.world_size);
      flag("master-addr", flags.master_addr);
      flag("master-port", flags.master_port);
      flag("rendezvous", flags.rendezvous);
      const parallel::ParallelOptions po = parallel::resolve(parallel::merge_settings(flags));
      if (po.distributed()) {
        if (!cmd->distributed)
          throw pirl::InputError("WORLD_SIZE = " + std::to_string(po.world_size) + ": `pirl " + name +
                                 "` runs in one process; distributed runs support simulate, train, run and control");
        a.comm = parallel::connect(po);
      }
    }
    // Small networks train fastest on one intra-op thread; sampling uses
    // its own workers (--threads). The BLAS under LibTorch gets one too
    // (core/threads.hpp).
    set_compute_threads(1);
    return cmd->run(a);
  } catch (const pirl::Interrupted& e) {
    err << "pirl " << name << ": " << pirl::printable(e.what()) << "\n";
    return 128 + e.signal();
  } catch (const pirl::InputError& e) {
    err << "pirl " << name << ": error: " << pirl::printable(e.what()) << "\n";
    return 2;
  } catch (const cxxopts::exceptions::exception& e) {
    err << "pirl " << name << ": error: " << pirl::printable(e.what()) << "\n";
    return 2;
  } catch (const pirl::RuntimeFailure& e) {
    err << "pirl " << name << ": failed: " << pirl::printable(e.what()) << "\n";
    return 1;
  } catch (const std::exception& e) {
    err << "pirl " << name << ": failed: " << pirl::printable(e.what()) << "\n";
    return 1;
  }
}

}  // namespace pirl::app
