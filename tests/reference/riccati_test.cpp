// Riccati references: the closed form against RK45, and the reduced
// (per-feature) solution against the full-dimensional matrix Riccati on the
// paper's 3-d system, which tests the comparison-theorem reduction itself.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "io/config.hpp"
#include "io/problem.hpp"
#include "reference/exact_solution.hpp"
#include "reference/riccati.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

using reference::ScalarRiccati;

TEST(ScalarRiccati, ClosedFormMatchesRk45) {
  reference::OdeOptions ode;
  ode.rtol = ode.atol = 1e-12;
  struct Case {
    double a, alpha, r2, rT;
  };
  // unstable, stable, zero drift, no running cost with a = 0 (γ = 0), 1000-d scale
  for (Case c : {Case{1, 2, 0.5, 0.5}, Case{-1.5, 1, 0.3, 2}, Case{0, 1, 1, 0}, Case{0, 1, 0, 0.7},
                 Case{1.1, 500, 0.002, 0.002}}) {
    ScalarRiccati r(c.a, c.alpha, c.r2, c.rT);
    for (double tau : {0.0, 0.05, 0.5, 1.5, 4.0}) {
      auto cf = r.at_horizon(tau);
      auto ode_s = r.integrate(tau, ode);
      EXPECT_NEAR(cf.P, ode_s.P, 1e-10 * std::max(1.0, std::abs(cf.P))) << c.a << " " << c.alpha << " tau " << tau;
      EXPECT_NEAR(cf.q, ode_s.q, 1e-10 * std::max(1.0, std::abs(cf.q))) << c.a << " " << c.alpha << " tau " << tau;
    }
  }
}

TEST(ScalarRiccati, StationaryLimitAndControl) {
  const double a = 1.0, alpha = 2.0, r2 = 0.5;
  ScalarRiccati r(a, alpha, r2, 0.5);
  const double gamma = std::sqrt(a * a + 2 * alpha * r2);
  EXPECT_NEAR(r.at_horizon(40.0).P, (a + gamma) / alpha, 1e-12);
  const double P = r.at_horizon(0.7).P;
  EXPECT_NEAR(r.control(1.3, 0.7), -std::sqrt(alpha) * P * 1.3, 1e-14);
  EXPECT_DOUBLE_EQ(r.at_horizon(0.0).P, 1.0);  // P(T) = 2 r_T
  EXPECT_DOUBLE_EQ(r.at_horizon(0.0).q, 0.0);
}

TEST(MatrixRiccati, EqualsReducedRiccatiOnPaper3d) {
  auto cfg = io::load_config(test::source_path("experiments/value_3d.json"));
  RunContext ctx;
  ctx.progress = false;
  io::Problem p = io::build_problem(cfg, ctx);
  ASSERT_TRUE(p.model().exact);
  ASSERT_TRUE(reference::riccati_applies(p.model()));
  reference::ReducedRiccati reduced(p.model(), cfg.problem.T, {0.0, 0.5, 1.0}, cfg.reference);
  EXPECT_LT(reduced.summary().ode_check, 1e-10);

  const auto* W = p.features->linear_weights();
  ASSERT_NE(W, nullptr);
  Eigen::MatrixXd Wd(*W);
  const auto& spec = p.cost.spec();
  reference::MatrixRiccati full(p.sde.A().dense(), p.sde.sigma().matrix(),
                                reference::feature_quadratic(Wd, spec.weights),
                                reference::feature_quadratic(Wd, spec.terminal_weights));
  const std::vector<double> ts = {0.0, 0.3, 0.5, 1.0, 1.4, 1.5};
  std::vector<double> taus;
  for (double t : ts) taus.push_back(cfg.problem.T - t);
  auto states = full.at_horizons(taus);
  std::mt19937_64 gen(42);
  std::normal_distribution<double> N(0.0, 1.5);
  double worst = 0.0;
  for (size_t s = 0; s < ts.size(); ++s)
    for (int trial = 0; trial < 50; ++trial) {
      Eigen::Vector3d x(N(gen), N(gen), N(gen));
      const double v_full = states[s].cost_to_go(x);
      const double v_red = reduced.cost_to_go(p.features->value(x), ts[s]);
      worst = std::max(worst, std::abs(v_full - v_red));
    }
  EXPECT_LT(worst, 1e-8);
  // P_full = Wᵀ diag(P_i) W: the full solution is a function of p(x) only.
  const auto& fr = reduced.features();
  Eigen::Vector2d Pi(fr[0].at_horizon(1.5).P, fr[1].at_horizon(1.5).P);
  Eigen::MatrixXd expect = Wd.transpose() * Pi.asDiagonal() * Wd;
  EXPECT_LT((states[0].P - expect).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(ExactSolution, AutoChoosesRiccatiForValue3dAndRejectsItForSafety) {
  auto cfg = io::load_config(test::source_path("experiments/value_3d.json"));
  RunContext ctx;
  ctx.progress = false;
  io::Problem p = io::build_problem(cfg, ctx);
  auto sol = reference::make_exact_solution(p.model(), cfg.problem.T, cfg.grid.xi, cfg.grid.t, cfg.reference);
  EXPECT_EQ(sol->method(), "riccati");
  Eigen::Vector2d xi(1.5, 1.2);
  EXPECT_NEAR(sol->value(xi, 0.5), std::exp(-sol->cost_to_go(xi, 0.5)), 1e-15);

  auto scfg = io::load_config(test::source_path("experiments/safety_3d.json"));
  io::Problem sp = io::build_problem(scfg, ctx);
  auto opt = scfg.reference;
  opt.method = reference::ReferenceMethod::riccati;
  try {
    reference::make_exact_solution(sp.model(), scfg.problem.T, scfg.grid.xi, scfg.grid.t, opt);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("reference.method"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace pirl
