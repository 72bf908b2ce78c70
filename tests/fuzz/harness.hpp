// The fuzzing harnesses: one input through the config loader, one through
// the dataset CSV reader. Shared by the libFuzzer targets (fuzz_*.cpp, built
// with -DPIRL_FUZZ=ON under clang with ASan and UBSan) and by a regression
// test of the ordinary build that replays the seed corpus
// (tests/io/fuzz_replay_test.cpp).
//
// The contract under test: any input either loads or throws InputError (exit
// 2 with a message). Any other exception, a crash, a leak or undefined
// behaviour is a finding.
#pragma once
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "io/config.hpp"
#include "io/dataset_csv.hpp"
#include "io/json_reader.hpp"
#include "io/variants.hpp"

namespace pirl::fuzz {

// The file a config input is written to: the loader reads files (a config's
// "base" names another file relative to it), so the harness goes through one.
// One folder per process, under TMPDIR (or /tmp).
inline const std::string& config_file() {
  static const std::string path = [] {
    const char* tmp = std::getenv("TMPDIR");
    auto dir = std::filesystem::path(tmp && *tmp ? tmp : "/tmp") / ("pirl_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    return (dir / "fuzz.json").string();
  }();
  return path;
}

// Config input: optional leading lines "--set key.path=value", then the JSON
// document, through the CLI's loader (io::load_experiment: parse, base chain,
// overrides, scale, sweep points, validation of each).
inline int config_one(const uint8_t* data, size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> sets;
  while (text.rfind("--set ", 0) == 0) {
    const size_t eol = text.find('\n');
    sets.push_back(text.substr(6, eol == std::string::npos ? std::string::npos : eol - 6));
    text = eol == std::string::npos ? std::string() : text.substr(eol + 1);
  }
  {
    std::ofstream out(config_file(), std::ios::binary | std::ios::trunc);
    out << text;
  }
  try {
    io::load_experiment(config_file(), sets);
  } catch (const InputError&) {
  }
  return 0;
}

// Dataset input: optional meta JSON first, ended by a line "---", then the
// CSV. Read once without expectations and once as the training data of a
// 2-feature value problem with T = 1.5.
inline int dataset_one(const uint8_t* data, size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size), meta;
  if (!text.empty() && text[0] == '{') {
    const size_t sep = text.find("\n---\n");
    meta = text.substr(0, sep);
    text = sep == std::string::npos ? std::string() : text.substr(sep + 5);
  }
  io::DatasetExpectation loose, strict;
  strict.k = 2;
  strict.check_problem = true;
  strict.T = 1.5;
  for (const auto* e : {&loose, &strict}) {
    std::istringstream in(text);
    try {
      io::parse_dataset_csv(in, "fuzz.csv", meta, "fuzz.meta.json", *e);
    } catch (const InputError&) {
    }
  }
  return 0;
}

}  // namespace pirl::fuzz
