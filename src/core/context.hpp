// The run context handed to every algorithm: threads, seed, logging.
// Algorithms never build one themselves and there is no global state.
#pragma once
#include <cstdint>
#include <iostream>
#include <string>

namespace pirl {

struct RunContext {
  int threads = 1;               // worker threads for parallel loops
  uint64_t seed = 0;             // base seed; streams are derived from it
  std::ostream* log = &std::cerr;  // progress and notices
  bool progress = true;          // show progress lines
  std::string device = "cpu";    // tensor device for training ("cpu")
};

}  // namespace pirl
