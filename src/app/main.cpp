// pirl <command> CONFIG.json [--out DIR] [--seed N] [--threads N] [--set key.path=value]...
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>

#include "app/cli.hpp"
#include "core/interrupt.hpp"
#include "core/machine.hpp"

int main(int argc, char** argv) {
  // SIGINT / SIGTERM end long commands cleanly (checkpoint or partial
  // statistics, exit 130 / 143) instead of killing them mid-write.
  pirl::install_interrupt_handlers();
  // Stable tensor allocation: freed memory stays in the heap (core/machine.hpp).
  pirl::tune_heap_for_tensors();
  const int code = pirl::app::run_cli(argc, argv, std::cerr);
  // `pirl launch` has nothing of its own to tear down once its ranks are
  // done; LibTorch's static destructors would add a fifth of a second to the
  // wall time of every job.
  if (argc > 1 && std::strcmp(argv[1], "launch") == 0) {
    std::cout.flush();
    std::fflush(nullptr);
    std::_Exit(code);
  }
  return code;
}
