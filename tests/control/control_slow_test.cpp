// The control benchmarks (experiments/control_3d.json, control_1000d.json):
// the PINN controller's expected cost within 2 % of the exact optimal
// controller's and far below zero control; the importance-sampling
// refinement needing at least 10x fewer rollouts than the naive path-integral
// estimate of u* at a fixed error. Minutes each (ctest -L slow).
#include <cmath>

#include <gtest/gtest.h>

#include "support/test_support.hpp"

namespace pirl {
namespace {

void check_benchmark(const std::string& config) {
  auto dir = test::fresh_dir("run");
  auto r = test::run_pirl({"control", test::source_path(config), "--out", dir.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "metrics.json");
  const auto& c = m["cost"];
  const double gap = c["pinn_gap_pct"].get<double>(), gap_se = c["pinn_gap_pct_se"].get<double>();
  EXPECT_LT(gap + 4 * gap_se, 2.0) << "PINN gap " << gap << " +- " << gap_se << " %";
  const double pinn = c["pinn"]["mean"].get<double>(), zero = c["zero"]["mean"].get<double>();
  EXPECT_LT(pinn, 0.5 * zero);
  EXPECT_GT(c["zero_gap_pct"].get<double>() - 10 * c["zero_gap_pct_se"].get<double>(), 0.0);
  // The exact controller's realised cost is the Riccati value up to noise and
  // the O(dt) Euler bias of dt = 0.01 (about 1 % here).
  EXPECT_NEAR(c["optimal"]["mean"].get<double>(), c["riccati_value"].get<double>(),
              4 * c["optimal"]["se"].get<double>() + 0.01 * c["riccati_value"].get<double>());
  // The closed loop stays inside the box the PINN was trained on.
  EXPECT_LT(m["closed_loop"]["visited"]["pinn"]["outside_grid_fraction"].get<double>(), 0.01);

  ASSERT_GE(m["refine"]["states"].size(), 1u);
  for (const auto& s : m["refine"]["states"]) {
    EXPECT_GT(s["variance_ratio"].get<double>(), 10.0);
    const auto& first = s["fixed_error"][0];  // ε = the IS error at its smallest N
    const double ratio = first["how"] == "interpolated" ? first["rollouts_ratio"].get<double>()
                                                         : first["rollouts_ratio_fit"].get<double>();
    EXPECT_GT(ratio, 10.0) << first.dump();
    EXPECT_GT(s["importance"]["ess_fraction"].get<double>(), 0.5);
  }
}

TEST(ControlBenchmark, Value3d) { check_benchmark("experiments/control_3d.json"); }

TEST(ControlBenchmark, Value1000d) { check_benchmark("experiments/control_1000d.json"); }

}  // namespace
}  // namespace pirl
