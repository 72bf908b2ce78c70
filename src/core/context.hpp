// The run context handed to every algorithm: threads, seed, logging.
// Algorithms never build one themselves and there is no global state.
#pragma once
#include <atomic>
#include <cstdint>
#include <iostream>
#include <string>

#include "core/communicator.hpp"

namespace pirl {

struct RunContext {
  int threads = 1;               // worker threads for parallel loops
  uint64_t seed = 0;             // base seed; streams are derived from it
  std::ostream* log = &std::cerr;  // progress and notices
  bool progress = true;          // show progress lines
  std::string device = "cpu";    // tensor device for training ("cpu")
  // The process group of a distributed run (implemented in parallel/), or
  // null: a single process, which creates nothing and pays nothing for it.
  Communicator* comm = nullptr;
  // Set by the CLI to its SIGINT/SIGTERM flag (core/interrupt.hpp): nonzero
  // asks long loops to stop at the next unit of work. Null: never interrupted.
  const std::atomic<int>* interrupt = nullptr;

  // The signal that asked to stop, or 0.
  int rank() const { return comm ? comm->rank() : 0; }
  int world_size() const { return comm ? comm->size() : 1; }
  // Only rank 0 writes files and prints results.
  bool writes() const { return rank() == 0; }

  int interrupted() const { return interrupt ? interrupt->load(std::memory_order_relaxed) : 0; }
};

}  // namespace pirl
