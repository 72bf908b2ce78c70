// Before a command starts: how much memory and time it will take, estimated
// from the config alone, so that a typo such as paths = 1e12 or a grid step of
// 1e-6 costs seconds, not a night or the machine.
//
// The estimate counts the big allocations of each stage (the dense matrices
// of the system, the level-set samples of the reduction, the dataset and the
// samplers' per-thread state, the finite-difference grids, the training
// tensors) and the dominant loop of each (normals drawn, grid updates, PINN
// point-steps), with throughputs measured on the project's machines
// (docs/performance.md). It is an order of magnitude, not a promise: good enough to catch a
// run that cannot fit, not to schedule one.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "io/config.hpp"

namespace pirl::io {

struct ResourceItem {
  std::string what;               // "Monte Carlo dataset (reduced)"
  std::string detail;             // the sizes that drive it, e.g. "1e12 start points x 16 times"
  double bytes = 0.0;             // peak memory it holds
  double seconds = 0.0;           // single-core time it takes (before dividing by threads)
  bool parallel = false;          // whether --threads divides `seconds`
  std::vector<std::string> keys;  // config keys (or flags) that change it
};

struct ResourceEstimate {
  std::vector<ResourceItem> items;
  int threads = 1;
  double bytes() const;    // sum of the items (stages that coexist are all counted)
  double seconds() const;  // wall time with `threads` workers for the parallel items
};

// What a command does beyond the config.
struct ResourceOptions {
  std::string command = "run";   // reduce | simulate | reference | train | run | bench | control
  int threads = 1;
  std::string train_data = "mc";  // train: mc | exact | a CSV file
  int64_t data_rows = -1;         // train with a CSV: its row count
  bool sample_complexity = false; // simulate --sample-complexity
};

ResourceEstimate estimate_resources(const ExperimentConfig& cfg, const ResourceOptions& opt);

// MemAvailable of a /proc/meminfo text, in bytes; -1 when it is absent.
double parse_mem_available(const std::string& meminfo);
// This machine's MemAvailable in bytes (-1 when /proc/meminfo is unreadable).
double available_memory_bytes();

// Estimated run time beyond which a run is refused as a typo (30 days).
extern const double kMaxSeconds;

// Throws InputError (exit 2) when `e` needs more memory than `available`
// bytes, or more than kMaxSeconds of time (paths = 1e12, say): the message
// gives the figures, the largest items and the config keys that shrink them,
// and says that --force overrides. Does nothing when `force`; the memory check
// is skipped when `available` is unknown (< 0).
void check_resources(const ResourceEstimate& e, double available, bool force);

// One line: "about 1.2 GiB of memory and 3m20s (2 threads)".
std::string describe(const ResourceEstimate& e);

// "1.5 GiB", "512 B".
std::string format_bytes(double bytes);

}  // namespace pirl::io
