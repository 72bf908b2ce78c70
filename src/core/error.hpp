// Error types that map onto the CLI's exit codes.
#pragma once
#include <stdexcept>
#include <string>

namespace pirl {

// Invalid input: usage, config, data file. The CLI exits with code 2.
// The message names where the problem is (a JSON path, a file and line),
// the offending value and the rule it breaks.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A failure at run time: I/O, or a numerical breakdown. The CLI exits with 1.
class RuntimeFailure : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A run stopped by SIGINT / SIGTERM after saving what it had (a checkpoint,
// partial statistics). The CLI exits with 128 + signal (130, 143).
class Interrupted : public std::runtime_error {
 public:
  Interrupted(int signal, const std::string& what) : std::runtime_error(what), signal_(signal) {}
  int signal() const { return signal_; }

 private:
  int signal_;
};

// Format "path: message" (or just message when path is empty).
[[noreturn]] void throw_input(const std::string& path, const std::string& message);

}  // namespace pirl
