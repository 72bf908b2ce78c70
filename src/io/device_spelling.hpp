// The device spellings of a config's "device" and of --device, parsed and
// checked against this LibTorch build and machine where the input enters.
#pragma once
#include <string>

#include <torch/cuda.h>

#include "core/error.hpp"

namespace pirl::io {

// True for "cpu", "cuda" and "cuda:<index>": the spellings pirl accepts.
inline bool is_device_spelling(const std::string& d) {
  if (d == "cpu" || d == "cuda") return true;
  return d.rfind("cuda:", 0) == 0 && d.size() > 5 && d.size() < 10 &&
         d.find_first_not_of("0123456789", 5) == std::string::npos;
}

// Throws InputError "<where>: ..." unless `d` is a device this LibTorch build
// and machine have. The Debian build is CPU-only, so any cuda is refused.
inline void validate_device(const std::string& d, const std::string& where) {
  if (d == "cpu") return;
  if (!is_device_spelling(d))
    throw_input(where, "expected \"cpu\", \"cuda\" or \"cuda:<index>\", got \"" + d + "\"");
  if (!torch::cuda::is_available())
    throw_input(where, "\"" + d +
                           "\": this LibTorch build (or machine) has no CUDA device; it runs on the CPU only: use "
                           "\"cpu\"");
  const long index = d.size() > 5 ? std::stol(d.substr(5)) : 0;
  if (index >= long(torch::cuda::device_count()))
    throw_input(where, "\"" + d + "\": only " + std::to_string(torch::cuda::device_count()) +
                           " CUDA device(s) (cuda:0..)");
}

}  // namespace pirl::io
