// Finite-difference references against closed forms: Riccati (value), the
// reflection principle for zero drift and for OU started below a barrier at
// its equilibrium (safety), grid refinement, and the product of 1-D solutions
// against one 2-D grid on the paper's safety-3d problem.
#include <cmath>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "core/grid.hpp"
#include "io/config.hpp"
#include "io/problem.hpp"
#include "reference/exact_solution.hpp"
#include "reference/fd.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

using reduction::Fit1D;

// One feature dξ = aξ dt + √α dB, safe set ξ <= b.
reduction::ReducedModel survival_model(double alpha, double a, double b) {
  reduction::ReducedModel m;
  m.problem = reduction::ProblemKind::safety;
  m.features = {{Fit1D::constant_fit(alpha), Fit1D::affine_fit(a, 0.0)}};
  systems::CostSpec c;
  c.kind = systems::CostSpec::Kind::min_affine;
  c.C = Eigen::MatrixXd::Constant(1, 1, -1.0);
  c.d = Eigen::VectorXd::Constant(1, b);
  m.cost = systems::FeatureCost(c);
  return m;
}

reference::ReferenceOptions fd_options(int points, double dt, bool split = true) {
  reference::ReferenceOptions o;
  o.method = reference::ReferenceMethod::fd;
  o.fd_points = points;
  o.fd_dt = dt;
  o.fd_split = split;
  return o;
}

// max over the region and t > 0 of |F_fd − closed form|.
template <class Exact>
double survival_error(const reduction::ReducedModel& m, const reference::ReferenceOptions& o, Exact exact) {
  const std::vector<double> xs = make_axis(-2.0, -0.2, 0.1), ts = make_axis(0.0, 1.0, 0.1);
  auto sol = reference::make_exact_solution(m, 1.0, {xs}, ts, o);
  double err = 0.0;
  Eigen::VectorXd xi(1);
  for (double t : ts)
    for (double x : xs) {
      xi[0] = x;
      const double want = t == 0.0 ? 1.0 : exact(x, t);
      err = std::max(err, std::abs(sol->value(xi, t) - want));
    }
  return err;
}

TEST(FiniteDifferences, ZeroDriftSurvivalIsErf) {
  const double alpha = 2.0, b = 0.0;
  auto m = survival_model(alpha, 0.0, b);
  auto o = reference::ReferenceOptions{};
  o.method = reference::ReferenceMethod::fd;
  double err = survival_error(m, o, [&](double x, double t) { return std::erf((b - x) / std::sqrt(2 * alpha * t)); });
  EXPECT_LT(err, 1e-4);  // measured 2.6e-5 at the defaults (401 points, dt 1e-3)
}

TEST(FiniteDifferences, OuSurvivalFromBelowItsEquilibrium) {
  // NOTES.md: P = erf(|ξ0| / √(2v)), v = α(1 − e^{−2at}) / (2a), barrier at 0.
  for (double a : {-1.0, 1.0}) {
    const double alpha = 1.0;
    auto m = survival_model(alpha, a, 0.0);
    auto o = reference::ReferenceOptions{};
    o.method = reference::ReferenceMethod::fd;
    double err = survival_error(m, o, [&](double x, double t) {
      const double v = alpha * (1 - std::exp(-2 * a * t)) / (2 * a);
      return std::erf(std::abs(x) / std::sqrt(2 * v));
    });
    EXPECT_LT(err, 1e-4) << "a = " << a;
  }
}

TEST(FiniteDifferences, SecondOrderUnderGridRefinement) {
  const double alpha = 2.0;
  auto m = survival_model(alpha, 0.0, 0.0);
  auto exact = [&](double x, double t) { return std::erf(-x / std::sqrt(2 * alpha * t)); };
  std::vector<double> errs;
  for (int n : {101, 201, 401}) errs.push_back(survival_error(m, fd_options(n, 0.2 / (n - 1)), exact));
  // h and dt halve together; Crank–Nicolson is second order in both.
  for (size_t i = 1; i < errs.size(); ++i) {
    const double ratio = errs[i - 1] / errs[i];
    EXPECT_GT(ratio, 3.0) << "errors " << errs[i - 1] << " -> " << errs[i];
    EXPECT_LT(ratio, 5.5) << "errors " << errs[i - 1] << " -> " << errs[i];
  }
  EXPECT_LT(errs.back(), 5e-5);
}

struct Loaded {
  io::ExperimentConfig cfg;
  io::Problem problem;
};

Loaded load(const std::string& file) {
  auto cfg = io::load_config(test::source_path(file));
  RunContext ctx;
  ctx.progress = false;
  io::Problem p = io::build_problem(cfg, ctx);
  return {std::move(cfg), std::move(p)};
}

double max_diff(const reference::ExactSolution& a, const reference::ExactSolution& b, const io::ExperimentConfig& cfg) {
  double err = 0.0;
  for (double t : cfg.grid.t)
    for (double x1 : cfg.grid.xi[0])
      for (double x2 : cfg.grid.xi[1]) {
        Eigen::Vector2d xi(x1, x2);
        err = std::max(err, std::abs(a.value(xi, t) - b.value(xi, t)));
      }
  return err;
}

TEST(FiniteDifferences, ValueMatchesRiccatiOnValue3d) {
  auto L = load("experiments/value_3d.json");
  const auto& cfg = L.cfg;
  auto ric = reference::make_exact_solution(L.problem.model(), cfg.problem.T, cfg.grid.xi, cfg.grid.t, cfg.reference);
  ASSERT_EQ(ric->method(), "riccati");
  // Product of 1-D Crank–Nicolson solves at the defaults.
  auto o = cfg.reference;
  o.method = reference::ReferenceMethod::fd;
  auto fd1 = reference::make_exact_solution(L.problem.model(), cfg.problem.T, cfg.grid.xi, cfg.grid.t, o);
  EXPECT_EQ(fd1->method(), "fd_1d_product");
  EXPECT_LT(max_diff(*fd1, *ric, cfg), 1e-4);  // measured 6e-6 (401 points)
  // One 2-D Douglas-ADI grid.
  auto fd2 = reference::make_exact_solution(L.problem.model(), cfg.problem.T, cfg.grid.xi, cfg.grid.t,
                                            fd_options(201, 5e-3, false));
  EXPECT_EQ(fd2->method(), "fd_2d_adi");
  EXPECT_LT(max_diff(*fd2, *ric, cfg), 1e-4);  // measured 2.2e-5 (201², dt 5e-3)
}

TEST(FiniteDifferences, ValueAdiConvergesAtSecondOrder) {
  auto L = load("experiments/value_3d.json");
  const auto& cfg = L.cfg;
  auto ric = reference::make_exact_solution(L.problem.model(), cfg.problem.T, cfg.grid.xi, cfg.grid.t, cfg.reference);
  double coarse = max_diff(*reference::make_exact_solution(L.problem.model(), cfg.problem.T, cfg.grid.xi, cfg.grid.t,
                                                           fd_options(101, 1e-2, false)),
                           *ric, cfg);
  double fine = max_diff(*reference::make_exact_solution(L.problem.model(), cfg.problem.T, cfg.grid.xi, cfg.grid.t,
                                                         fd_options(201, 5e-3, false)),
                         *ric, cfg);
  EXPECT_GT(coarse / fine, 3.0) << coarse << " -> " << fine;  // measured 8.8e-5 -> 2.2e-5
  EXPECT_LT(coarse / fine, 5.5) << coarse << " -> " << fine;
}

TEST(FiniteDifferences, Safety3dProductEqualsTwoDimensionalGrid) {
  auto L = load("experiments/safety_3d.json");
  const auto& cfg = L.cfg;
  const auto& m = L.problem.model();
  auto prod = reference::make_exact_solution(m, cfg.problem.T, cfg.grid.xi, cfg.grid.t, fd_options(201, 2.5e-3));
  auto grid = reference::make_exact_solution(m, cfg.problem.T, cfg.grid.xi, cfg.grid.t, fd_options(201, 2.5e-3, false));
  EXPECT_EQ(prod->method(), "fd_1d_product");
  EXPECT_EQ(grid->method(), "fd_2d_adi");
  // Same grids and steps, so the difference is the splitting error of ADI
  // alone (measured 1.2e-5); both are ~3e-4 from the converged answer.
  EXPECT_LT(max_diff(*prod, *grid, cfg), 5e-5);
  // Converged product (defaults: 401 points, dt 1e-3) against the coarse one.
  auto fine = reference::make_exact_solution(m, cfg.problem.T, cfg.grid.xi, cfg.grid.t, cfg.reference);
  EXPECT_LT(max_diff(*prod, *fine, cfg), 5e-4);
  Eigen::Vector2d out(4.5, 1.0);
  EXPECT_EQ(fine->value(out, 0.5), 0.0);  // outside the safe set
  Eigen::Vector2d in(1.0, 1.0);
  EXPECT_DOUBLE_EQ(fine->value(in, 0.0), 1.0);
}

TEST(FiniteDifferences, CoupledBarrierOnTwoDimensionalGrid) {
  // Safe set ξ1 + ξ2 <= 4 with zero drift: ξ1 + ξ2 is a Brownian motion with
  // diffusion α1 + α2, so F = erf((4 − ξ1 − ξ2)/√(2(α1 + α2)t)). The barrier
  // is not a grid line (Shortley–Weller nodes next to it).
  reduction::ReducedModel m;
  m.problem = reduction::ProblemKind::safety;
  m.features = {{Fit1D::constant_fit(2.0), Fit1D::constant_fit(0.0)}, {Fit1D::constant_fit(1.0), Fit1D::constant_fit(0.0)}};
  systems::CostSpec c;
  c.kind = systems::CostSpec::Kind::min_affine;
  c.C = Eigen::MatrixXd(1, 2);
  c.C << -1, -1;
  c.d = Eigen::VectorXd::Constant(1, 4.0);
  m.cost = systems::FeatureCost(c);
  const std::vector<double> ax = make_axis(1.0, 2.0, 0.1), ts = make_axis(0.0, 1.0, 0.1);
  auto sol = reference::make_exact_solution(m, 1.0, {ax, ax}, ts, fd_options(201, 2.5e-3));
  EXPECT_EQ(sol->method(), "fd_2d_adi");
  double err = 0.0;
  for (double t : ts)
    for (double a : ax)
      for (double b : ax) {
        Eigen::Vector2d xi(a, b);
        double want = t == 0.0 ? (a + b < 4 ? 1.0 : 0.0) : std::erf(std::max(0.0, 4 - a - b) / std::sqrt(6 * t));
        err = std::max(err, std::abs(sol->value(xi, t) - want));
      }
  EXPECT_LT(err, 1e-3);  // measured 6.4e-4: the oblique barrier limits accuracy (see report)
}

TEST(FiniteDifferences, RejectsCoupledProblemsBeyondTwoFeatures) {
  reduction::ReducedModel m;
  m.problem = reduction::ProblemKind::safety;
  for (int i = 0; i < 3; ++i) m.features.push_back({Fit1D::constant_fit(1.0), Fit1D::constant_fit(0.0)});
  systems::CostSpec c;
  c.kind = systems::CostSpec::Kind::min_affine;
  c.C = Eigen::MatrixXd::Constant(1, 3, -1.0);
  c.d = Eigen::VectorXd::Constant(1, 4.0);
  m.cost = systems::FeatureCost(c);
  std::vector<double> ax = {1.0, 2.0};
  try {
    reference::make_exact_solution(m, 1.0, {ax, ax, ax}, {0.5}, fd_options(51, 1e-2));
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("reference.method"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace pirl
