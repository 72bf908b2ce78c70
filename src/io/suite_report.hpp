// The records of `pirl suite`: REPORT.md (the paper's numbers beside ours,
// with every image copied into report/ beside it, since REPORT.md is
// committed and run directories are not) and the suite's metrics.json.
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/timer.hpp"
#include "io/suite.hpp"

namespace pirl::io {

struct SuiteReportInfo {
  std::string suite_path;           // the suite file as given on the command line
  int threads = 1;                  // sampling threads
  uint64_t seed = 1;
  const Stopwatch* invocation = nullptr;  // the command's clock (this invocation's wall time)
};

// Writes `report` (and report/<id>/ images beside it), then metrics.json in
// s.out: scale, wall_s, experiments_wall_s, report, experiments[*] {id, ok,
// reused, error, wall_s, dir}.
// A sample_complexity experiment's own record in `out`: from the metrics of
// its Monte Carlo runs (mode -> metrics.json of simulate --sample-complexity)
// and of its PINN sweep over simulate.paths, the three curves (n_paths,
// pct_err, abs_err and a time each) and one plot, sample_complexity.png, of
// them; writes metrics.json and returns it.
nlohmann::json write_sample_complexity_entry(const std::filesystem::path& out, const std::string& title,
                                             const std::vector<std::pair<std::string, nlohmann::json>>& mc,
                                             const nlohmann::json& pinn);

void write_suite_report(const SuiteSpec& suite, const SuiteSummary& s, const std::filesystem::path& report,
                        const SuiteReportInfo& info);

}  // namespace pirl::io
