// `pirl launch -n N -- <command> ...`: N local processes of one job, for
// tests and single-node use, like torchrun --standalone. Each gets RANK,
// WORLD_SIZE, LOCAL_RANK, LOCAL_WORLD_SIZE, MASTER_ADDR = 127.0.0.1 and a free
// loopback MASTER_PORT. SIGINT / SIGTERM are forwarded to every rank; when a
// rank fails (non-zero exit or killed), the others are stopped and the job
// fails naming the rank.
#pragma once
#include <functional>
#include <ostream>
#include <string>
#include <vector>

namespace pirl::parallel {

struct LaunchOptions {
  int nproc = 1;                      // ranks (1..256)
  std::vector<std::string> command;   // argv of each rank
  std::string master_addr = "127.0.0.1";
  int master_port = 0;                // 0: a free port, chosen by the kernel
  double grace_s = 10.0;              // after a failure: SIGTERM, then SIGKILL after this long
  // When set, each rank is a fork of the launcher that runs the command in
  // process (its exit code is the rank's) instead of exec'ing `command`:
  // a pirl command then starts without loading the binary and LibTorch again.
  std::function<int(const std::vector<std::string>& command)> run_in_child;
};

// Runs the job; returns the launcher's exit code: 0 when every rank exited 0;
// 1 when a rank failed (2 when the first failure was a rank's input error,
// exit 2); 128 + signal when interrupted. Messages go to `err`.
int launch(const LaunchOptions& o, std::ostream& err);

// A TCP port on `addr` that is free now (bind to port 0, read it back).
int free_port(const std::string& addr);

}  // namespace pirl::parallel
