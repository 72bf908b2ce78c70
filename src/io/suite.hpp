// The suite file of `pirl suite` (experiments/suite.json) and what a suite
// run produced: one outcome per experiment, for REPORT.md and metrics.json.
//
// The suite file lists experiments; each names a config (relative to the
// suite file), the command that runs it ("run", which expands sweeps,
// "sample_complexity", or "features", which expands sweeps too), extra
// assignments, optional variants (the paper's way of measuring, where it
// differs) and the report rows: a metric path in the run's metrics.json and
// the paper's number. A path with "[*]" expands into one row per element
// (sweep points, time slices, path counts), with the paper's numbers given as
// a table keyed by each element's label (or as a list in the same order).
// An entry with "seeds" runs its command once per seed, in <id>/seed_<s>/,
// and the report gives each row's median over the seeds with its range.
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/enum_names.hpp"

namespace pirl::io {

struct SuiteRow {
  std::string name;
  std::string metric;    // dotted path into metrics.json; may hold one "[*]"
  std::string label;     // for "[*]" rows: the path of each element's label
  nlohmann::json paper;  // number, list (for "[*]"), string, or null
  int digits = 3;
};

struct SuiteVariant {
  std::string name;
  std::vector<std::string> sets;
};

// What runs a suite entry: `pirl run` (which expands sweeps), the
// sample-complexity study, or `pirl features`.
enum class SuiteCommand { run, sample_complexity, features };
constexpr std::array<EnumName<SuiteCommand>, 3> enum_names(SuiteCommand) {
  return {{{SuiteCommand::run, "run"}, {SuiteCommand::sample_complexity, "sample_complexity"},
           {SuiteCommand::features, "features"}}};
}

struct SuiteEntry {
  std::string id, figure, title;
  SuiteCommand command = SuiteCommand::run;
  std::string config;
  std::vector<std::string> sets;  // "key.path=<JSON>"
  std::vector<SuiteVariant> variants;
  std::vector<SuiteRow> rows;
  std::vector<std::pair<std::string, std::vector<long long>>> mc;  // sample_complexity: mode -> path counts
  std::vector<uint64_t> seeds;  // empty: one run at the suite's --seed; else one per seed (variants: the first)
  std::string note;
};

// Where the run of one seed of a seeded entry lives: <dir>/seed_<seed>.
std::filesystem::path seed_dir(const std::filesystem::path& entry_dir, uint64_t seed);

struct SuiteSpec {
  std::string title;
  std::filesystem::path dir;  // folder of the suite file (configs are relative to it)
  std::string report;         // report file name, relative to dir
  std::vector<SuiteEntry> entries;
};

// Reads and validates a suite file (InputError naming the JSON path).
SuiteSpec parse_suite(const std::string& path);

// The commit checked out where the suite file lies: `git rev-parse --short=12
// HEAD`, with "+changes" when tracked files differ from it; "unknown" outside
// a git checkout. Reports name it, so that their numbers can be traced.
std::string source_commit(const std::filesystem::path& dir);

// The machine, for reports: the CPU model, the core count and whether the CPU
// has AVX-512 (the jet kernels differ, docs/determinism.md).
std::string machine_description();

// The scale of a suite run: the value of a "scale=..." among the --set
// assignments (JSON or a bare string), else "full".
std::string suite_scale(const std::vector<std::string>& sets);
// Whether that scale is "full" (the paper's sizes).
bool suite_full_scale(const std::vector<std::string>& sets);

// What one experiment of a suite run left.
struct SuiteOutcome {
  const SuiteEntry* entry = nullptr;
  nlohmann::json metrics;  // of the main run (of a seeded entry: its first seed's)
  std::vector<nlohmann::json> seed_metrics;  // a seeded entry's main runs, in entry->seeds order
  std::vector<nlohmann::json> variants;
  std::string error;       // non-empty: the run failed
  bool reused = false;     // from an earlier suite run (not selected by --only)
  double wall_s = 0;
  std::filesystem::path dir;
  std::string commit;      // source_commit() when it ran (suite_entry.json)
  std::string machine;     // machine_description() when it ran
};

struct SuiteSummary {
  std::string scale;
  std::filesystem::path out;           // the suite's output folder
  size_t ran = 0, failed = 0;          // experiments run by this invocation, and of those failed
  std::vector<SuiteOutcome> shown;     // in suite order: those run now, and earlier runs of the others
};

}  // namespace pirl::io
