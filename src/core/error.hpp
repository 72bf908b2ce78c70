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

// Format "path: message" (or just message when path is empty).
[[noreturn]] void throw_input(const std::string& path, const std::string& message);

}  // namespace pirl
