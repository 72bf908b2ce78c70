// The fuzzing harnesses (tests/fuzz/harness.hpp) on the seed corpus and on
// every input a fuzzer ever flagged (tests/fuzz/regressions/), in the
// ordinary build: each input loads or is an InputError, nothing else.
#include <filesystem>

#include <gtest/gtest.h>

#include "fuzz/harness.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

namespace fs = std::filesystem;

size_t replay(const std::vector<std::string>& dirs, int (*one)(const uint8_t*, size_t)) {
  size_t n = 0;
  for (const auto& d : dirs) {
    const fs::path dir = test::source_path(d);
    if (!fs::exists(dir)) continue;
    for (const auto& f : fs::recursive_directory_iterator(dir)) {
      if (!f.is_regular_file()) continue;
      const std::string bytes = test::read_text(f.path());
      EXPECT_NO_THROW(one(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size())) << f.path();
      ++n;
    }
  }
  return n;
}

TEST(FuzzReplay, SeedAndRegressionCorpora) {
  EXPECT_GT(replay({"experiments", "tests/data/bad_configs", "tests/fuzz/seeds/config", "tests/fuzz/regressions/config"},
                   fuzz::config_one),
            100u);
  EXPECT_GT(replay({"tests/data/bad_datasets", "tests/fuzz/seeds/dataset", "tests/fuzz/regressions/dataset"},
                   fuzz::dataset_one),
            25u);
}

}  // namespace
}  // namespace pirl
