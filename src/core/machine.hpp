#pragma once
#include <malloc.h>

#include <cstdlib>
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

// Keeps freed tensor memory in the heap instead of returning it to the kernel.
// LibTorch's CPU tensors above 128 KiB come from glibc malloc, which by
// default maps and unmaps each one, so every autograd step would pay page
// faults and zeroing for its intermediates, and its time would vary from run
// to run (docs/performance.md). Allocations up to 256 MiB come from the heap,
// and up to 512 MiB of it stays free. A user's own MALLOC_*_ variables win.
// Linux/glibc only; elsewhere a no-op.
inline void tune_heap_for_tensors() {
#if defined(__GLIBC__)
  for (const char* v : {"MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_"})
    if (std::getenv(v)) return;
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
  mallopt(M_TOP_PAD, 64 << 20);
#endif
}

}  // namespace pirl
