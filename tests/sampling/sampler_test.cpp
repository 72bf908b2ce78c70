// Monte Carlo samplers against closed forms, and full vs reduced.
#include <gtest/gtest.h>

#include <cmath>

#include "core/error.hpp"
#include "io/config.hpp"
#include "io/problem.hpp"
#include "sampling/exact_formulas.hpp"
#include "sampling/sampler.hpp"
#include "sampling/start_points.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

using sampling::Dataset;
using sampling::SimulateOptions;

RunContext quiet_ctx(uint64_t seed, int threads = 2) {
  RunContext c;
  c.seed = seed;
  c.threads = threads;
  c.progress = false;
  return c;
}

io::ExperimentConfig load(const std::string& name, const std::vector<std::string>& sets = {}) {
  return io::load_config(test::source_path("experiments/" + name), sets);
}

// Exact φ of the paper's LQ problems from the reduced model (independent features).
double exact_phi_log(const reduction::ReducedModel& m, const std::vector<double>& xi, double tau) {
  double V = 0;
  const auto& w = m.cost.spec().weights;
  const auto& wT = m.cost.spec().terminal_weights;
  for (int i = 0; i < m.k(); ++i) {
    const auto& f = m.features[size_t(i)];
    V += test::scalar_lq_value(f.drift.slope, f.alpha.value, w[i], wT[i], xi[size_t(i)], tau);
  }
  return -V;
}

TEST(Sampler, ReducedValue3dMatchesRiccatiAtEveryGridPoint) {
  // The paper code's cost scaling (0.05 ξ², value_3d_code.json). With the
  // text's cost (0.5 ξ², value_3d.json) the weights exp(−S) are so heavy-
  // tailed that even 10⁵ paths give 12–37% relative standard errors at long
  // horizons and 10³ paths miss φ by orders of magnitude with a small sample
  // SE, so no 4-SE statement is possible there with affordable paths.
  // dt_sim = 0.005 with the trapezoid cost rule: with 2·10⁴ paths at
  // dt_sim = 0.01 the largest |z| over the grid was 3.9, so the Euler bias
  // is far below the 1000-path standard error used here. 1500 points at
  // 4 SE: for Gaussian z, all pass with probability ≈ 0.91 (fixed seed).
  auto cfg = load("value_3d_code.json", {"simulate.dt_sim=0.005", "simulate.paths=1000"});
  auto problem = io::build_problem(cfg, quiet_ctx(1));
  auto xi = sampling::tensor_grid(cfg.grid.xi);
  sampling::SamplerSummary s;
  Dataset d = sampling::simulate_reduced(problem.model(), cfg.problem.kind, cfg.problem.T, xi, cfg.grid.t,
                                         cfg.simulate, quiet_ctx(1), &s);
  ASSERT_EQ(d.rows.size(), xi.size() * cfg.grid.t.size());
  EXPECT_EQ(s.paths, int64_t(xi.size()) * 1000);
  int checked = 0;
  double worst_z = 0;
  for (const auto& r : d.rows) {
    const double exact = std::exp(exact_phi_log(problem.model(), r.xi, r.horizon));
    EXPECT_NEAR(r.horizon, cfg.problem.T - r.t, 1e-12);
    if (r.horizon == 0) {
      EXPECT_NEAR(r.value, exact, 1e-12 * exact);
      continue;
    }
    ASSERT_GT(r.stderr_value, 0);
    const double z = (r.value - exact) / r.stderr_value;
    worst_z = std::max(worst_z, std::abs(z));
    EXPECT_LT(std::abs(z), 4.0) << "xi = (" << r.xi[0] << ", " << r.xi[1] << "), t = " << r.t << ": MC "
                                << r.value << " +- " << r.stderr_value << ", exact " << exact;
    ++checked;
  }
  EXPECT_EQ(checked, 100 * 15);
  RecordProperty("worst_z", std::to_string(worst_z));
}

// Two estimates agree when their difference is within 4 combined SEs.
void expect_agree(const sampling::DataRow& a, const sampling::DataRow& b, const std::string& what) {
  const double se = std::hypot(a.stderr_value, b.stderr_value);
  EXPECT_LT(std::abs(a.value - b.value), 4 * se)
      << what << " at xi = (" << a.xi[0] << ", " << a.xi[1] << "), t = " << a.t << ": " << a.value << " vs " << b.value;
}

void full_vs_reduced(const std::string& config, int64_t paths, double dt_sim) {
  auto cfg = load(config, {"simulate.dt_sim=" + std::to_string(dt_sim), "simulate.paths=" + std::to_string(paths)});
  auto problem = io::build_problem(cfg, quiet_ctx(1));
  std::vector<Eigen::VectorXd> xi = {Eigen::Vector2d(1.1, 1.1), Eigen::Vector2d(1.5, 2.0), Eigen::Vector2d(2.0, 1.3)};
  auto x0 = sampling::lift_starts(*problem.features, xi, sampling::Lift::min_norm, {});
  Dataset full = sampling::simulate_full(problem.sde, *problem.features, problem.cost, cfg.problem.kind,
                                         cfg.problem.T, x0, cfg.grid.t, cfg.simulate, quiet_ctx(5));
  Dataset red = sampling::simulate_reduced(problem.model(), cfg.problem.kind, cfg.problem.T, xi, cfg.grid.t,
                                           cfg.simulate, quiet_ctx(6));
  ASSERT_EQ(full.rows.size(), red.rows.size());
  for (size_t i = 0; i < full.rows.size(); ++i) {
    ASSERT_NEAR(full.rows[i].xi[0], red.rows[i].xi[0], 1e-9);
    if (full.rows[i].horizon == 0) continue;
    expect_agree(full.rows[i], red.rows[i], config);
    // Both carry the same Euler bias: for linear features the full and the
    // reduced Euler schemes agree in law.
  }
}

// value_3d_code: see above for why the text's cost has no usable SE.
TEST(Sampler, FullAndReducedAgreeOnValue3d) { full_vs_reduced("value_3d_code.json", 4000, 0.01); }

TEST(Sampler, FullAndReducedAgreeOnValue1000d) { full_vs_reduced("value_1000d.json", 1000, 0.1); }

// dx = dw in 3-d with ξ = (x1 + x2, x3): zero drift, α = (2, 1), safe set
// ξ ≤ (1.5, 1.5). Euler is exact for this process, so the bridge-corrected
// estimate is unbiased at any step, and discrete monitoring is biased up.
io::ExperimentConfig zero_drift_safety(const std::vector<std::string>& extra) {
  auto cfg = load("safety_3d.json", extra);
  return cfg;
}

std::vector<std::string> zero_drift_sets(const std::string& mode, bool bridge, int64_t paths) {
  return {"system.drift.A.dense=[[0,0,0],[0,0,0],[0,0,0]]",
          "cost.d=[1.5,1.5]",
          "grid.xi=[{\"values\":[0.0,0.5,1.0]},{\"values\":[-0.5,0.5]}]",
          "simulate.dt_sim=0.1",
          "simulate.mode=" + mode,
          std::string("simulate.bridge=") + (bridge ? "true" : "false"),
          "simulate.paths=" + std::to_string(paths)};
}

double zero_drift_exact(const sampling::DataRow& r) {
  return test::survival_below_zero_drift(2.0, 1.5, r.xi[0], r.horizon) *
         test::survival_below_zero_drift(1.0, 1.5, r.xi[1], r.horizon);
}

Dataset run_config(const io::ExperimentConfig& cfg, uint64_t seed) {
  auto problem = io::build_problem(cfg, quiet_ctx(1));
  auto xi = sampling::tensor_grid(cfg.grid.xi);
  if (cfg.simulate.mode == SimulateOptions::Mode::full) {
    auto x0 = sampling::lift_starts(*problem.features, xi, cfg.simulate.lift, cfg.simulate.lift_state);
    return sampling::simulate_full(problem.sde, *problem.features, problem.cost, cfg.problem.kind, cfg.problem.T,
                                   x0, cfg.grid.t, cfg.simulate, quiet_ctx(seed));
  }
  return sampling::simulate_reduced(problem.model(), cfg.problem.kind, cfg.problem.T, xi, cfg.grid.t, cfg.simulate,
                                    quiet_ctx(seed));
}

void safety_bias_and_bridge(const std::string& mode) {
  const int64_t paths = 20000;
  Dataset disc = run_config(zero_drift_safety(zero_drift_sets(mode, false, paths)), 3);
  Dataset brid = run_config(zero_drift_safety(zero_drift_sets(mode, true, paths)), 3);
  int biased = 0, compared = 0;
  for (size_t i = 0; i < disc.rows.size(); ++i) {
    const auto& a = disc.rows[i];
    const auto& b = brid.rows[i];
    const double ex = zero_drift_exact(a);
    if (a.horizon == 0) {
      EXPECT_EQ(a.value, ex);
      continue;
    }
    ++compared;
    // Discrete monitoring misses crossings between steps: biased upwards.
    EXPECT_GE(a.value - ex, -4 * a.stderr_value) << mode << " discrete, t = " << a.t;
    if (a.value - ex > 4 * a.stderr_value) ++biased;
    EXPECT_LT(std::abs(b.value - ex), 4 * b.stderr_value)
        << mode << " bridge at xi = (" << b.xi[0] << ", " << b.xi[1] << "), t = " << b.t << ": " << b.value
        << " +- " << b.stderr_value << ", exact " << ex;
  }
  // At dt = 0.1 the upward bias exceeds 4 SE at (nearly) every point.
  EXPECT_GE(biased, compared * 9 / 10) << mode;
}

TEST(Sampler, SafetyCoarseStepDiscreteBiasedBridgeUnbiasedReduced) { safety_bias_and_bridge("reduced"); }
TEST(Sampler, SafetyCoarseStepDiscreteBiasedBridgeUnbiasedFull) { safety_bias_and_bridge("full"); }

TEST(Sampler, SafetyOuBarrierAtEquilibrium) {
  // The paper's 3-d drift (a = 1 for both features), safe set ξ ≥ 0.
  auto cfg = load("safety_3d.json", {"cost.C=[[1,0],[0,1]]", "cost.d=[0,0]",
                                     "grid.xi=[{\"values\":[0.5,1.0]},{\"values\":[0.5,1.5]}]",
                                     "simulate.dt_sim=0.01", "simulate.paths=20000", "simulate.bridge=true"});
  Dataset d = run_config(cfg, 8);
  for (const auto& r : d.rows) {
    const double ex = test::survival_above_equilibrium(1.0, 2.0, r.xi[0], r.horizon) *
                      test::survival_above_equilibrium(1.0, 1.0, r.xi[1], r.horizon);
    if (r.horizon == 0) continue;
    EXPECT_LT(std::abs(r.value - ex), 4 * r.stderr_value) << "t = " << r.t << ": " << r.value << " vs " << ex;
  }
}

TEST(Sampler, LargeCostsGiveFiniteValue) {
  // w = 500: S ~ 1e3 over the horizon, so exp(−S) underflows in double; the
  // log-space estimate of V̄ must stay finite. (Under Q such costs make the
  // path integral useless as an estimator of the optimal V ≈ 95 — V̄ comes
  // out ~745 — which is why the test asserts finiteness, not accuracy.)
  auto cfg = load("value_3d.json", {"cost.weights=[500,500]", "simulate.dt_sim=0.01", "simulate.paths=200",
                                    "grid.xi=[{\"values\":[1.1,2.0]},{\"values\":[1.5]}]"});
  Dataset d = run_config(cfg, 4);
  auto problem = io::build_problem(cfg, quiet_ctx(1));
  double largest = 0;
  for (const auto& r : d.rows) {
    ASSERT_TRUE(std::isfinite(r.value));
    ASSERT_TRUE(std::isfinite(r.stderr_value));
    ASSERT_TRUE(std::isfinite(r.log_value));
    ASSERT_TRUE(std::isfinite(r.stderr_log));
    EXPECT_GE(r.value, 0.0);
    const double V = -r.log_value;
    EXPECT_GT(V, 0.0);
    largest = std::max(largest, V);
    if (r.horizon == 0) {
      const double Vex = -exact_phi_log(problem.model(), r.xi, 0.0);  // = r_T(ξ)
      EXPECT_NEAR(V, Vex, 1e-9 * Vex);
    }
  }
  EXPECT_GT(largest, 709.0);  // beyond exp's range: φ̄ itself underflowed
}

TEST(Sampler, SameOutputForAnyThreadCount) {
  auto cfg = load("value_3d.json", {"simulate.paths=300", "simulate.block=32", "simulate.dt_sim=0.05"});
  auto problem = io::build_problem(cfg, quiet_ctx(1));
  auto xi = sampling::tensor_grid(cfg.grid.xi);
  auto one = sampling::simulate_reduced(problem.model(), cfg.problem.kind, cfg.problem.T, xi, cfg.grid.t,
                                        cfg.simulate, quiet_ctx(9, 1));
  auto three = sampling::simulate_reduced(problem.model(), cfg.problem.kind, cfg.problem.T, xi, cfg.grid.t,
                                          cfg.simulate, quiet_ctx(9, 3));
  ASSERT_EQ(one.rows.size(), three.rows.size());
  for (size_t i = 0; i < one.rows.size(); ++i) {
    EXPECT_EQ(one.rows[i].value, three.rows[i].value);
    EXPECT_EQ(one.rows[i].stderr_value, three.rows[i].stderr_value);
  }
}

TEST(Sampler, RejectsBadLibraryInput) {
  auto cfg = load("value_3d.json");
  auto problem = io::build_problem(cfg, quiet_ctx(1));
  auto opt = cfg.simulate;
  opt.paths = 0;
  std::vector<Eigen::VectorXd> xi = {Eigen::Vector2d(1, 1)};
  EXPECT_THROW(sampling::simulate_reduced(problem.model(), cfg.problem.kind, 1.5, xi, cfg.grid.t, opt, quiet_ctx(1)),
               InputError);
  opt = cfg.simulate;
  opt.dt_sim = 0.04;  // does not divide the horizons 0.1, 0.2, ...
  EXPECT_THROW(sampling::simulate_reduced(problem.model(), cfg.problem.kind, 1.5, xi, cfg.grid.t, opt, quiet_ctx(1)),
               InputError);
  std::vector<Eigen::VectorXd> bad = {Eigen::Vector3d(1, 1, 1)};
  EXPECT_THROW(sampling::simulate_reduced(problem.model(), cfg.problem.kind, 1.5, bad, cfg.grid.t, cfg.simulate,
                                          quiet_ctx(1)),
               InputError);
  EXPECT_THROW(sampling::simulate_full(problem.sde, *problem.features, problem.cost, cfg.problem.kind, 1.5,
                                       {Eigen::VectorXd::Zero(4)}, cfg.grid.t, cfg.simulate, quiet_ctx(1)),
               InputError);
}

TEST(StartPoints, LiftsOntoLevelSets) {
  auto cfg = load("value_1000d.json");
  auto f = systems::make_features(cfg.features, cfg.n());
  std::vector<Eigen::VectorXd> xi = {Eigen::Vector2d(1.5, 2.0)};
  auto x = sampling::lift_starts(*f, xi, sampling::Lift::min_norm, {});
  EXPECT_NEAR(x[0][0], 1.5 / 500, 1e-15);
  EXPECT_NEAR(x[0][999], 2.0 / 500, 1e-15);
  Eigen::VectorXd x0 = Eigen::VectorXd::LinSpaced(1000, -1, 1);
  auto y = sampling::lift_starts(*f, xi, sampling::Lift::state, x0);
  EXPECT_LT((f->value(y[0]) - xi[0]).norm(), 1e-10);
  // The shift is along the feature directions only: constant within a block.
  EXPECT_NEAR((y[0] - x0)[3] - (y[0] - x0)[400], 0.0, 1e-14);
  auto grid = sampling::tensor_grid({{1, 2}, {3, 4, 5}});
  ASSERT_EQ(grid.size(), 6u);
  EXPECT_EQ(grid[1][1], 4);
  EXPECT_EQ(grid[3][0], 2);
}

}  // namespace
}  // namespace pirl
