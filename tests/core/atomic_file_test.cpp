#include <gtest/gtest.h>

#include "core/atomic_file.hpp"
#include "core/rng.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

TEST(AtomicFile, UncommittedWriteLeavesNothing) {
  auto dir = test::fresh_dir("atomic");
  {
    AtomicFile f(dir / "result.csv");
    f.stream() << "half written";
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "result.csv"));
  EXPECT_TRUE(std::filesystem::is_empty(dir));
  write_file_atomic(dir / "result.csv", "done\n");
  EXPECT_EQ(test::read_text(dir / "result.csv"), "done\n");
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir), {}), 1);
}

TEST(Philox, KnownAnswerAndStreamIndependence) {
  // Random123 known-answer test for philox4x32-10 (counter = key = 0).
  auto b = Philox4x32::generate({0, 0, 0, 0}, 0);
  EXPECT_EQ(b[0], 0x6627e8d5u);
  EXPECT_EQ(b[1], 0xe169c58du);
  EXPECT_EQ(b[2], 0xbc57ac4cu);
  EXPECT_EQ(b[3], 0x9b00dbd8u);
  RandomStream a(1, 0), c(1, 1), a2(1, 0);
  double x = a.normal(), y = c.normal();
  EXPECT_NE(x, y);
  EXPECT_EQ(x, a2.normal());
}

TEST(Philox, NormalMomentsWithinStandardError) {
  RandomStream r(42, 3);
  const int n = 200000;
  double s1 = 0, s2 = 0, s4 = 0;
  for (int i = 0; i < n; ++i) {
    double z = r.normal();
    s1 += z;
    s2 += z * z;
    s4 += z * z * z * z;
  }
  double mean = s1 / n, var = s2 / n, kurt = s4 / n;
  EXPECT_LT(std::abs(mean), 4.0 / std::sqrt(n));
  EXPECT_LT(std::abs(var - 1.0), 4.0 * std::sqrt(2.0 / n));
  EXPECT_LT(std::abs(kurt - 3.0), 4.0 * std::sqrt(96.0 / n));
}

}  // namespace
}  // namespace pirl
