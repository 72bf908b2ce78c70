// How a process joins a process group: torchrun's conventions (the
// environment variables RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT), or a
// file rendezvous shared by the ranks, or the same settings as CLI flags
// (which win over the environment).
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "parallel/communicator.hpp"

namespace pirl::parallel {

struct ParallelOptions {
  int rank = 0;              // this process, 0 .. world_size − 1
  int world_size = 1;        // processes in the job; 1: single process, no process group
  std::string master_addr;   // TCPStore host (rank 0 serves it)
  int master_port = 0;       // TCPStore port
  std::string rendezvous;    // file rendezvous (c10d::FileStore path); replaces addr/port
  double timeout_s = 120.0;  // rendezvous and collective timeout
  bool distributed() const { return world_size > 1; }
};

// Raw settings, as given (flags or environment); empty = not given.
struct ParallelSettings {
  std::string rank, world_size, master_addr, master_port, rendezvous;
};

// The environment's RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT and
// PIRL_RENDEZVOUS, overridden by whatever `flags` sets.
ParallelSettings merge_settings(const ParallelSettings& flags);

// Validates: WORLD_SIZE an integer in 1..4096, RANK an integer in
// [0, WORLD_SIZE), and with WORLD_SIZE > 1 either a rendezvous file or
// MASTER_ADDR plus MASTER_PORT in 1..65535. Throws InputError (exit 2)
// naming the setting, the value and the rule.
ParallelOptions resolve(const ParallelSettings& s);

// Joins the process group (blocks until every rank has joined, or the
// timeout). Only for distributed() options; Gloo on MASTER_ADDR's interface
// (the launcher uses 127.0.0.1). Throws RuntimeFailure when the rendezvous fails.
std::unique_ptr<Communicator> connect(const ParallelOptions& o);

}  // namespace pirl::parallel
