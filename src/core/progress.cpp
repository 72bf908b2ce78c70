#include "core/progress.hpp"

#include <unistd.h>

#include <cstdio>
#include <iostream>
#include <sstream>

namespace pirl {

std::string format_duration(double s) {
  char buf[32];
  if (!(s >= 0)) return "?";
  if (s < 60) {
    std::snprintf(buf, sizeof buf, "%.1fs", s);
  } else if (s < 3600) {
    std::snprintf(buf, sizeof buf, "%dm%02ds", int(s / 60), int(s) % 60);
  } else {
    std::snprintf(buf, sizeof buf, "%dh%02dm", int(s / 3600), (int(s) % 3600) / 60);
  }
  return buf;
}

Progress::Progress(std::string label, int64_t total, std::string unit, std::ostream& out,
                   double min_interval_s, bool enabled, int64_t done_before)
    : label_(std::move(label)),
      total_(total),
      done_before_(done_before),
      unit_(std::move(unit)),
      out_(out),
      min_interval_s_(min_interval_s),
      enabled_(enabled),
      tty_(&out == &std::cerr ? ::isatty(2) != 0 : false),
      start_(std::chrono::steady_clock::now()),
      last_(start_) {}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::update(int64_t done, const std::string& extra) {
  if (!enabled_) return;
  auto now = std::chrono::steady_clock::now();
  if (printed_ && std::chrono::duration<double>(now - last_).count() < min_interval_s_) return;
  last_ = now;
  print(done, extra, false);
}

void Progress::finish(const std::string& extra) {
  if (!enabled_) return;
  print(total_, extra, true);
}

void Progress::print(int64_t done, const std::string& extra, bool final) {
  double el = elapsed_s();
  const int64_t since = done > done_before_ ? done - done_before_ : 0;
  double rate = el > 0 ? double(since) / el : 0.0;
  std::ostringstream line;
  line << "[" << label_ << "] " << done << "/" << total_ << " " << unit_;
  if (total_ > 0) line << " (" << int(100.0 * double(done) / double(total_)) << "%)";
  char buf[64];
  std::snprintf(buf, sizeof buf, " %.4g %s/s", rate, unit_.c_str());
  line << buf;
  if (final) {
    line << " done in " << format_duration(el);
  } else if (rate > 0 && total_ > 0) {
    line << " ETA " << format_duration(double(total_ - done) / rate);
  }
  if (!extra.empty()) line << " | " << extra;
  if (tty_) {
    out_ << "\r\033[K" << line.str() << (final ? "\n" : "") << std::flush;
  } else {
    out_ << line.str() << "\n" << std::flush;
  }
  printed_ = true;
}

}  // namespace pirl
