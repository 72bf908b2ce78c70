// SIGINT and SIGTERM as a flag that long loops poll between units of work (a
// training step, an L-BFGS chunk, a block of paths). The handler only stores
// the signal number: a loop that sees it finishes its unit, writes a
// checkpoint or partial statistics, and throws Interrupted, which the CLI
// turns into exit code 128 + signal (130, 143) and a message on how to resume.
#pragma once
#include <atomic>
#include <string>

namespace pirl {

// Installs the handlers (once per process; the binary's main does it). After
// the first signal the default action is restored, so a second Ctrl-C kills.
void install_interrupt_handlers();

// The flag: 0, or the number of the first signal received.
std::atomic<int>& interrupt_flag();

// "SIGINT", "SIGTERM", or "signal N".
std::string signal_name(int signal);

}  // namespace pirl
