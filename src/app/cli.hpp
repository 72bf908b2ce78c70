// The `pirl` command line as a function, so that tests can run the very code
// path of the binary (flag parsing, config loading, the command, the mapping of
// errors to exit codes) in-process, without paying LibTorch's start-up for
// each of hundreds of bad-input cases.
#pragma once
#include <ostream>

namespace pirl::app {

// argv[0] is the program name, argv[1] the command. Error messages go to `err`;
// returns the exit code: 0 success, 1 runtime failure, 2 invalid input,
// 128 + signal when interrupted (130 SIGINT, 143 SIGTERM).
int run_cli(int argc, char** argv, std::ostream& err);

}  // namespace pirl::app
