// pirl <command> CONFIG.json [--out DIR] [--seed N] [--threads N] [--set key.path=value]...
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
  return pirl::app::run_cli(argc, argv, std::cerr);
}
