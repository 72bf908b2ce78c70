// Shared helpers for the test suite: CLI runs, temp folders, source paths.
#pragma once
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "test_paths.hpp"

namespace pirl::test {

struct CliResult {
  int exit_code = -1;  // -1 when killed by a signal
  int signal = 0;      // the signal that killed it, if any
  std::string out;     // stdout
  std::string err;     // stderr
};

// The pirl binary running in the background (fork + exec), for tests that
// send it signals. Output goes to files, read by wait().
class PirlProcess {
 public:
  explicit PirlProcess(const std::vector<std::string>& args);
  ~PirlProcess();  // kills (SIGKILL) and reaps a process still running
  PirlProcess(const PirlProcess&) = delete;
  PirlProcess& operator=(const PirlProcess&) = delete;

  int pid() const { return pid_; }
  void signal(int sig) const;
  bool running();  // false once it has exited (it is then reaped)
  CliResult wait();

 private:
  int pid_ = -1;
  bool reaped_ = false;
  int status_ = 0;
  std::string out_, err_;
};

// Runs the pirl binary with `args` (each shell-quoted) and captures its output.
CliResult run_pirl(const std::vector<std::string>& args);

// Runs the binary's code path (app::run_cli) in this process: the same flag
// parsing, loading, command and exit-code mapping, without LibTorch's start-up
// per call. Captures std::cout and the error stream (not printf output).
CliResult run_pirl_in_process(const std::vector<std::string>& args);

// A fresh, empty folder under the build tree, unique to the calling test.
std::filesystem::path fresh_dir(const std::string& name);

// Absolute path of a file in the source tree.
std::string source_path(const std::string& relative);

nlohmann::json read_json(const std::filesystem::path& p);
// Writes `j` as a config file and returns its path.
std::string write_config(const std::filesystem::path& dir, const std::string& name, const nlohmann::json& j);
std::string read_text(const std::filesystem::path& p);

}  // namespace pirl::test
