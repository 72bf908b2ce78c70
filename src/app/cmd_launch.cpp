// pirl launch -n N [--port P] -- <command> ...: N local ranks of one job
// (parallel/launch.hpp). A <command> that names a pirl command runs this
// binary; anything else is run as a program (it finds RANK, WORLD_SIZE,
// MASTER_ADDR and MASTER_PORT in its environment).
#include <unistd.h>

#include <climits>
#include <cstdlib>
#include <iostream>

#include "app/cli.hpp"
#include "app/commands.hpp"
#include "core/interrupt.hpp"
#include "core/error.hpp"
#include "parallel/launch.hpp"

namespace pirl::app {

namespace {

const char* kUsage =
    "usage: pirl launch -n N [--port P] [--grace S] -- <command> [args...]\n"
    "  starts N local ranks on 127.0.0.1 with RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT set;\n"
    "  <command> is a pirl command (simulate, train, run, control) or a program.\n"
    "  SIGINT/SIGTERM are forwarded; if a rank fails, the others get SIGTERM (SIGKILL after --grace S,\n"
    "  default 10) and the job exits 1, naming the rank.\n";

int parse_count(const std::string& flag, const std::string& v, int lo, int hi) {
  char* end = nullptr;
  const long n = std::strtol(v.c_str(), &end, 10);
  if (v.empty() || *end != '\0' || n < lo || n > hi)
    throw InputError(flag + ": expected an integer in " + std::to_string(lo) + ".." + std::to_string(hi) + ", got '" +
                     v + "'");
  return int(n);
}

std::string self_exe() {
  char buf[PATH_MAX];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) throw RuntimeFailure("launch: cannot find the pirl binary (/proc/self/exe)");
  return std::string(buf, size_t(n));
}

}  // namespace

int run_launch(int argc, char** argv, std::ostream& err) {
  try {
    parallel::LaunchOptions o;
    bool have_n = false;
    int i = 2;
    for (; i < argc; ++i) {
      const std::string arg = argv[i];
      if (arg == "--") {
        ++i;
        break;
      }
      if (arg == "-h" || arg == "--help") {
        std::cout << kUsage;
        return 0;
      }
      auto value = [&](const std::string& flag) -> std::string {
        if (i + 1 >= argc) throw InputError(flag + ": expected a value");
        return argv[++i];
      };
      if (arg == "-n" || arg == "--nproc" || arg == "--nproc-per-node") {
        o.nproc = parse_count(arg, value(arg), 1, 256);
        have_n = true;
      } else if (arg.rfind("--nproc-per-node=", 0) == 0) {
        o.nproc = parse_count("--nproc-per-node", arg.substr(17), 1, 256);
        have_n = true;
      } else if (arg == "--grace") {
        o.grace_s = parse_count(arg, value(arg), 0, 3600);
      } else if (arg == "--port") {
        o.master_port = parse_count(arg, value(arg), 1, 65535);
      } else {
        throw InputError("launch: unknown argument '" + arg + "' (the job's command goes after --)\n" + kUsage);
      }
    }
    if (!have_n) throw InputError(std::string("launch: -n N is required\n") + kUsage);
    for (; i < argc; ++i) o.command.push_back(argv[i]);
    if (o.command.empty()) throw InputError(std::string("launch: no command after --\n") + kUsage);
    for (const auto& c : all_commands())
      if (c.name == o.command[0] && c.run) {
        o.command.insert(o.command.begin(), self_exe());
        // A rank of a pirl command is a fork of this process, which has the
        // binary and LibTorch loaded: it starts at once, where an exec would
        // load them again (a second process start on the job's critical path).
        o.run_in_child = [](const std::vector<std::string>& command) {
          interrupt_flag().store(0);
          install_interrupt_handlers();  // as main() does for a command of its own
          std::vector<std::string> args = command;
          std::vector<char*> argv;
          for (auto& a : args) argv.push_back(a.data());
          argv.push_back(nullptr);
          const int code = run_cli(int(args.size()), argv.data(), std::cerr);
          std::cout.flush();
          return code;
        };
        break;
      }
    return parallel::launch(o, err);
  } catch (const InputError& e) {
    err << "pirl launch: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    err << "pirl launch: failed: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace pirl::app
