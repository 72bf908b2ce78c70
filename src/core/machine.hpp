#pragma once
#include <ctime>
#include <fstream>
#include <string>

namespace pirl {

// The CPU model from /proc/cpuinfo, for reports and benchmark output.
inline std::string cpu_model_name() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("model name", 0) == 0) {
      auto pos = line.find(':');
      if (pos != std::string::npos) return line.substr(line.find_first_not_of(" \t", pos + 1));
    }
  }
  return "unknown CPU";
}

// "YYYY-MM-DD HH:MM UTC", for the headers of generated reports.
inline std::string today_utc() {
  std::time_t now = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
  return buf;
}

}  // namespace pirl
