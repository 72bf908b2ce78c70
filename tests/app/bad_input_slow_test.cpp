// Every case of the bad-input corpus through the pirl binary, end to end
// (about 1 s of LibTorch start-up each, hence the slow label).
#include <gtest/gtest.h>

#include "app/bad_input_corpus.hpp"

namespace pirl {
namespace {

namespace corpus = test::corpus;

TEST(BadInputCorpusBinary, EveryCaseExitsTwoWithALocatedMessageAndNoResult) {
  auto scratch = test::fresh_dir("scratch");
  std::vector<corpus::Case> all = corpus::config_cases(scratch), d = corpus::dataset_cases(scratch),
                            m = corpus::model_cases(scratch);
  all.insert(all.end(), d.begin(), d.end());
  all.insert(all.end(), m.begin(), m.end());
  size_t passed = 0;
  for (const auto& c : all) {
    SCOPED_TRACE(c.name);
    passed += corpus::check_case(c, test::run_pirl(c.args)) ? 1 : 0;
  }
  EXPECT_EQ(passed, all.size()) << passed << " of " << all.size() << " cases pass";
  RecordProperty("cases", int(all.size()));
  RecordProperty("passed", int(passed));
}

}  // namespace
}  // namespace pirl
