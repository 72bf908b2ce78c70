// A progress line for long runs: done/total, rate, ETA and free-form fields.
#pragma once
#include <chrono>
#include <cstdint>
#include <ostream>
#include <string>

namespace pirl {

class Progress {
 public:
  // `unit` names what is counted ("paths", "steps"). Lines go to `out` at most
  // every `min_interval_s` seconds; on a terminal the line is rewritten in place.
  // `done_before` units were complete when this process started (a resumed
  // run): the rate and the ETA count only the units done since.
  Progress(std::string label, int64_t total, std::string unit, std::ostream& out,
           double min_interval_s = 1.0, bool enabled = true, int64_t done_before = 0);

  // Reports that `done` units are complete; `extra` is appended (e.g. losses).
  void update(int64_t done, const std::string& extra = "");
  // Prints the final line with the total time.
  void finish(const std::string& extra = "");

  double elapsed_s() const;

 private:
  void print(int64_t done, const std::string& extra, bool final);

  std::string label_;
  int64_t total_;
  int64_t done_before_;
  std::string unit_;
  std::ostream& out_;
  double min_interval_s_;
  bool enabled_;
  bool tty_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_;
  bool printed_ = false;
};

// Seconds formatted as "12.3s", "4m05s" or "1h02m".
std::string format_duration(double seconds);

}  // namespace pirl
