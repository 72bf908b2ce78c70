// core/progress.hpp: the progress line's counts, and its rate on a resumed
// run, which counts only the units done by this process.
#include <gtest/gtest.h>

#include <chrono>
#include <sstream>
#include <thread>

#include "core/progress.hpp"

namespace pirl {
namespace {

TEST(Progress, FinalLineCountsTheTotal) {
  std::ostringstream out;
  Progress p("train", 100, "steps", out, 0.0, true);
  p.update(40, "loss 1");
  p.finish();
  const std::string s = out.str();
  EXPECT_NE(s.find("[train] 40/100 steps (40%)"), std::string::npos) << s;
  EXPECT_NE(s.find("| loss 1"), std::string::npos) << s;
  EXPECT_NE(s.find("[train] 100/100 steps (100%)"), std::string::npos) << s;
  EXPECT_NE(s.find("done in"), std::string::npos) << s;
}

// A run resumed at its last step did no steps here: its rate is 0, not the
// whole run's steps over the few microseconds this process took. Resumed at
// step 90, 10 steps in >= 50 ms: at most 200 steps/s, where the 100 steps of
// the whole run would read as at least 1000 steps/s over 100 ms.
TEST(Progress, ResumedRunsRateCountsOnlyItsOwnSteps) {
  std::ostringstream at_end;
  Progress done("features", 3200, "steps", at_end, 0.0, true, 3200);
  done.finish();
  EXPECT_NE(at_end.str().find("3200/3200 steps (100%) 0 steps/s"), std::string::npos) << at_end.str();

  std::ostringstream out;
  Progress p("train", 100, "steps", out, 0.0, true, 90);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  p.update(100);
  const std::string s = out.str();
  const size_t at = s.find("(100%) ");
  ASSERT_NE(at, std::string::npos) << s;
  const double rate = std::stod(s.substr(at + 7));
  EXPECT_GT(rate, 0.0) << s;
  EXPECT_LE(rate, 200.0) << s;
}

}  // namespace
}  // namespace pirl
