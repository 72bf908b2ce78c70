// The batch normal generator: exactness of its polynomial kernels, agreement
// with a scalar reference built on pirl::Philox4x32, and its distribution.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/rng.hpp"
#include "sampling/normals.hpp"

namespace pirl {
namespace {

TEST(Normals, PolynomialLogMatchesStdLog) {
  RandomStream u(3, 4);
  double worst = 0;
  for (int i = 0; i < 200000; ++i) {
    double x = u.uniform();
    if (i % 3 == 0) x = std::pow(x, 40.0);  // reach tiny arguments too
    if (x <= 0) continue;
    worst = std::max(worst, std::abs(sampling::fast_log(x) - std::log(x)) / std::max(1.0, std::abs(std::log(x))));
  }
  EXPECT_LT(worst, 1e-14);
  EXPECT_NEAR(sampling::fast_log(0.5 / 4294967296.0), std::log(0.5 / 4294967296.0), 1e-13);
}

TEST(Normals, QuadrantSincosIsOnTheCircleAndUniformInAngle) {
  RandomStream u(5, 6);
  double worst = 0;
  for (int i = 0; i < 100000; ++i) {
    uint32_t w = uint32_t(u.uniform() * 4294967296.0);
    double c, s;
    sampling::fast_sincos_quadrant(w, &c, &s);
    const double q = double(w >> 30), x = (double(w & 0x3FFFFFFFu) + 0.5) / 1073741824.0;
    const double th = q * M_PI / 2 + (x - 0.5) * M_PI / 2;
    worst = std::max({worst, std::abs(c - std::cos(th)), std::abs(s - std::sin(th))});
  }
  EXPECT_LT(worst, 1e-15 * 8);
}

// Scalar re-implementation of the documented layout with std::log/cos/sin.
std::vector<double> reference_normals(uint64_t seed, uint64_t stream, uint64_t first, size_t count) {
  std::vector<double> out;
  for (uint64_t g = 0; out.size() < count; ++g) {
    double batch[32];
    for (int l = 0; l < 8; ++l) {
      uint64_t idx = first + 8 * g + uint64_t(l);
      auto b = Philox4x32::generate({uint32_t(idx), uint32_t(idx >> 32), uint32_t(stream), uint32_t(stream >> 32)}, seed);
      for (int pair = 0; pair < 2; ++pair) {
        double u1 = (double(b[size_t(2 * pair)]) + 0.5) / 4294967296.0;
        uint32_t w = b[size_t(2 * pair + 1)];
        double th = double(w >> 30) * M_PI / 2 + ((double(w & 0x3FFFFFFFu) + 0.5) / 1073741824.0 - 0.5) * M_PI / 2;
        double r = std::sqrt(-2 * std::log(u1));
        batch[16 * pair + l] = r * std::cos(th);
        batch[16 * pair + 8 + l] = r * std::sin(th);
      }
    }
    for (int j = 0; j < 32 && out.size() < count; ++j) out.push_back(batch[j]);
  }
  return out;
}

TEST(Normals, BatchKernelMatchesScalarReference) {
  const size_t n = 1000;  // not a multiple of 32: the tail path too
  std::vector<double> z(n);
  sampling::fill_normals(0x1234567890ABCDEFull, (7ull << 32) | 3, 96, z.data(), n);
  auto ref = reference_normals(0x1234567890ABCDEFull, (7ull << 32) | 3, 96, n);
  double worst = 0;
  for (size_t i = 0; i < n; ++i) worst = std::max(worst, std::abs(z[i] - ref[i]));
  EXPECT_LT(worst, 1e-13);
}

TEST(Normals, StreamPositionAdvancesByWholeBatches) {
  sampling::NormalStream a(9, 1);
  std::vector<double> x(40), y(24);
  a.fill(x.data(), 40);  // consumes two batches (16 blocks)
  a.fill(y.data(), 24);
  std::vector<double> ref(96);
  sampling::fill_normals(9, 1, 0, ref.data(), 96);
  for (int i = 0; i < 40; ++i) EXPECT_EQ(x[size_t(i)], ref[size_t(i)]);
  for (int i = 0; i < 24; ++i) EXPECT_EQ(y[size_t(i)], ref[size_t(64 + i)]);
  EXPECT_EQ(a.drawn(), 64u);
}

double normal_cdf(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

TEST(Normals, MomentsTailsAndKolmogorovSmirnov) {
  const size_t n = size_t(1) << 22;
  std::vector<double> z(n);
  sampling::fill_normals(2024, 11, 0, z.data(), n);
  double m1 = 0, m2 = 0, m3 = 0, m4 = 0;
  size_t t3 = 0, t4 = 0, tneg = 0;
  for (double v : z) {
    m1 += v;
    m2 += v * v;
    m3 += v * v * v;
    m4 += v * v * v * v;
    t3 += std::abs(v) > 3;
    t4 += std::abs(v) > 4;
    tneg += v < -2;
  }
  const double N = double(n);
  m1 /= N;
  m2 /= N;
  m3 /= N;
  m4 /= N;
  // Tolerances: 4 standard errors of each sample statistic under N(0,1).
  EXPECT_NEAR(m1, 0.0, 4 / std::sqrt(N));
  EXPECT_NEAR(m2, 1.0, 4 * std::sqrt(2 / N));
  EXPECT_NEAR(m3, 0.0, 4 * std::sqrt(15 / N));
  EXPECT_NEAR(m4, 3.0, 4 * std::sqrt(96 / N));
  auto tail_check = [&](size_t count, double p) {
    EXPECT_NEAR(double(count) / N, p, 4 * std::sqrt(p * (1 - p) / N)) << "tail probability " << p;
  };
  tail_check(t3, 2 * normal_cdf(-3));
  tail_check(t4, 2 * normal_cdf(-4));
  tail_check(tneg, normal_cdf(-2));
  // Kolmogorov–Smirnov on a 2^18 subsample: D·√n below 1.95 (p = 0.001).
  std::vector<double> s(z.begin(), z.begin() + (1 << 18));
  std::sort(s.begin(), s.end());
  double D = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    double F = normal_cdf(s[i]);
    D = std::max({D, double(i + 1) / double(s.size()) - F, F - double(i) / double(s.size())});
  }
  EXPECT_LT(D * std::sqrt(double(s.size())), 1.95);
  // Independence of consecutive outputs (lag-1 and across the cos/sin pair).
  double c1 = 0, c8 = 0;
  for (size_t i = 0; i + 8 < n; ++i) {
    c1 += z[i] * z[i + 1];
    c8 += z[i] * z[i + 8];
  }
  EXPECT_NEAR(c1 / N, 0.0, 4 / std::sqrt(N));
  EXPECT_NEAR(c8 / N, 0.0, 4 / std::sqrt(N));
}

TEST(Normals, StreamsAreDistinct) {
  std::vector<double> a(64), b(64);
  sampling::fill_normals(1, 0, 0, a.data(), 64);
  sampling::fill_normals(1, 1ull << 32, 0, b.data(), 64);
  int same = 0;
  for (int i = 0; i < 64; ++i) same += a[size_t(i)] == b[size_t(i)];
  EXPECT_EQ(same, 0);
}

}  // namespace
}  // namespace pirl
