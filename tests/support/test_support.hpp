// Shared helpers for the test suite: CLI runs, temp folders, source paths.
#pragma once
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "test_paths.hpp"

namespace pirl::test {

struct CliResult {
  int exit_code = -1;
  std::string out;  // stdout
  std::string err;  // stderr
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
