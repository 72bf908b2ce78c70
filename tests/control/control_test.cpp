// Controllers, closed-loop simulation and the importance-sampling refinement
// on the paper's 3-d linear-quadratic system, against the exact Riccati
// solution; statistical checks use tolerances of 4 standard errors.
#include <cmath>

#include <gtest/gtest.h>
#include <torch/script.h>

#include "control/closed_loop.hpp"
#include "control/controllers.hpp"
#include "control/refine.hpp"
#include "control/value_model.hpp"
#include "core/error.hpp"
#include "io/config.hpp"
#include "io/problem.hpp"
#include "reference/exact_solution.hpp"
#include "reference/riccati.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

struct Lq3d {
  io::ExperimentConfig cfg;
  io::Problem problem;
  std::unique_ptr<reference::ReducedRiccati> riccati;
  std::unique_ptr<control::LqController> optimal;
  RunContext ctx;

  Lq3d() : cfg(io::load_config(test::source_path("experiments/value_3d.json"))) {
    ctx.progress = false;
    problem = io::build_problem(cfg, ctx);
    riccati = std::make_unique<reference::ReducedRiccati>(problem.model(), cfg.problem.T, std::vector<double>{},
                                                          cfg.reference);
    optimal = std::make_unique<control::LqController>(*riccati, cfg.problem.T, *problem.features,
                                                      problem.sde.sigma());
  }
  double T() const { return cfg.problem.T; }
};

Eigen::MatrixXd some_states(int n, int B, double scale) {
  Eigen::MatrixXd X(n, B);
  for (int b = 0; b < B; ++b)
    for (int i = 0; i < n; ++i) X(i, b) = scale * std::sin(1.3 * b + 0.7 * i + 0.4) + 0.2 * i;
  return X;
}

models::FieldOptions field_options(int k, double T, torch::ScalarType) {
  models::FieldOptions fo;
  fo.k = k;
  for (int i = 0; i < k; ++i) {
    fo.lower.push_back(-3.0);
    fo.upper.push_back(3.0);
  }
  fo.lower.push_back(0.0);
  fo.upper.push_back(T);
  fo.output = models::OutputTransform::value_exp;
  fo.T = T;
  fo.seed = 11;
  fo.terminal.kind = models::TerminalCost::Kind::quadratic;
  fo.terminal.weights.assign(size_t(k), 0.5);
  return fo;
}

// A PINN with nonzero biases, so that every input direction matters.
models::PinnField perturbed_field(int k, double T, torch::ScalarType dtype) {
  models::PinnField f(field_options(k, T, dtype));
  f->to(dtype);
  torch::NoGradGuard g;
  for (auto& p : f->parameters()) p.add_(0.2 * torch::sin(torch::arange(p.numel()).view(p.sizes()).to(p.dtype())));
  return f;
}

TEST(LqController, MatchesFullMatrixRiccati) {
  Lq3d lq;
  const auto& W = *lq.problem.features->linear_weights();
  Eigen::MatrixXd Wd(W);
  Eigen::MatrixXd Q = reference::feature_quadratic(Wd, lq.cfg.cost.weights);
  reference::MatrixRiccati full(lq.problem.sde.A().dense(), lq.problem.sde.sigma().matrix(), Q, Q);
  Eigen::MatrixXd X = some_states(3, 5, 1.5);
  for (double t : {0.0, 0.7, 1.4}) {
    auto st = full.at_horizon(lq.T() - t);
    Eigen::MatrixXd u_full = -lq.problem.sde.sigma().matrix().transpose() * st.P * X;
    Eigen::MatrixXd u = lq.optimal->control(X, t);
    EXPECT_LT((u - u_full).cwiseAbs().maxCoeff(), 1e-8) << "t = " << t;
    for (int b = 0; b < X.cols(); ++b) EXPECT_NEAR(lq.optimal->value(X.col(b), t), st.cost_to_go(X.col(b)), 1e-8);
  }
}

TEST(ValueGradientController, ExactValueModelGivesTheLqControl) {
  Lq3d lq;
  auto v = control::riccati_value_model(*lq.riccati, lq.T());
  control::ValueGradientController c("exact-v", v, *lq.problem.features, lq.problem.sde.sigma());
  Eigen::MatrixXd X = some_states(3, 7, 2.0);
  for (double t : {0.0, 1.0}) {
    EXPECT_LT((c.control(X, t) - lq.optimal->control(X, t)).cwiseAbs().maxCoeff(), 1e-12);
    for (int b = 0; b < X.cols(); ++b) EXPECT_NEAR(c.value(X, t)[b], lq.optimal->value(X.col(b), t), 1e-12);
  }
}

// ∇ₓV by the chain rule (Wᵀ∇_ξV for linear p, autograd through p otherwise)
// against central differences of V(p(x), t).
void expect_gradient_matches_fd(const systems::FeatureMap& features, const systems::Diffusion& sigma, int k) {
  auto field = perturbed_field(k, 1.5, torch::kFloat64);
  control::ValueGradientController c("pinn", control::field_value_model(field), features, sigma);
  const int n = features.input_dim();
  Eigen::MatrixXd X = some_states(n, 4, 1.2);
  const double t = 0.6, h = 1e-5;
  Eigen::MatrixXd G = c.gradient(X, t);
  ASSERT_EQ(G.rows(), n);
  double worst = 0.0;
  for (int i = 0; i < n; ++i) {
    Eigen::MatrixXd Xp = X, Xm = X;
    Xp.row(i).array() += h;
    Xm.row(i).array() -= h;
    Eigen::VectorXd fd = (c.value(Xp, t) - c.value(Xm, t)) / (2 * h);
    for (int b = 0; b < X.cols(); ++b) {
      EXPECT_NEAR(G(i, b), fd[b], 1e-6 * std::max(1.0, std::abs(fd[b]))) << "x_" << i << ", state " << b;
      worst = std::max(worst, std::abs(G(i, b)));
    }
  }
  EXPECT_GT(worst, 1e-2);  // the gradient is not trivially zero
  Eigen::MatrixXd U = c.control(X, t);
  EXPECT_LT((U + sigma.matrix().transpose() * G).cwiseAbs().maxCoeff(), 1e-12);  // u = −σᵀ∇ₓV
}

TEST(ValueGradientController, ChainRuleMatchesFiniteDifferencesLinearFeatures) {
  Lq3d lq;
  expect_gradient_matches_fd(*lq.problem.features, lq.problem.sde.sigma(), 2);
}

TEST(ValueGradientController, ChainRuleMatchesFiniteDifferencesNonlinearFeatures) {
  systems::SquaredNormFeatures p(4, {{0, 1}, {2, 3}});
  systems::DiffusionSpec ds;
  ds.kind = systems::DiffusionSpec::Kind::dense;
  ds.dense = Eigen::MatrixXd::Identity(4, 4);
  ds.dense(0, 1) = 0.3;
  ds.dense(3, 2) = -0.5;
  systems::Diffusion sigma(ds, 4);
  expect_gradient_matches_fd(p, sigma, 2);
  // The feature Jacobian by autograd: ∂(x0² + x1²)/∂x = (2x0, 2x1, 0, 0).
  Eigen::Vector4d x(0.5, -1.0, 2.0, 0.25);
  Eigen::MatrixXd J = control::feature_jacobian(p, x);
  Eigen::MatrixXd Je(2, 4);
  Je << 1.0, -2.0, 0, 0, 0, 0, 4.0, 0.5;
  EXPECT_LT((J - Je).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(ValueGradientController, ControlsStayFiniteWherePhiUnderflows) {
  // ξ = (60, 40): V ≈ ½·60² + ... ≈ 2600, φ = e^{-V} is 0 in float32 and float64.
  Lq3d lq;
  auto field = perturbed_field(2, lq.T(), torch::kFloat32);
  auto dir = test::fresh_dir("tiny_phi");
  const std::string path = (dir / "model.pt").string();
  models::export_torchscript(field, path);
  auto v = control::load_value_model(path, 2);
  EXPECT_TRUE(v->log_space());
  control::ValueGradientController c("pinn", v, *lq.problem.features, lq.problem.sde.sigma());
  Eigen::MatrixXd X(3, 2);
  X << 30, 3, 30, 3, 40, 0.5;  // ξ = (60, 40) and (6, 0.5)
  const double t = 0.5;
  {
    torch::NoGradGuard g;
    auto xi = torch::tensor({60.0, 40.0}, torch::kFloat32).view({1, 2});
    ASSERT_EQ(field->forward(xi, torch::full({1, 1}, t)).item<float>(), 0.0f);  // φ̂ underflows
  }
  Eigen::MatrixXd U = c.control(X, t);
  ASSERT_TRUE(U.allFinite()) << U;
  // Against the same field in float64, through autograd on neg_log.
  auto f64 = perturbed_field(2, lq.T(), torch::kFloat64);
  control::ValueGradientController c64("pinn64", control::field_value_model(f64), *lq.problem.features,
                                       lq.problem.sde.sigma());
  Eigen::MatrixXd U64 = c64.control(X, t);
  for (int b = 0; b < 2; ++b)
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(U(i, b), U64(i, b), 1e-4 * std::max(1.0, std::abs(U64(i, b))));
  EXPECT_GT(U.col(0).norm(), 10.0);  // a large, finite control far from the target

  // A model that only gives φ (no neg_log): fine where φ is representable,
  // a located runtime failure where it underflows.
  torch::jit::Module m("PhiOnly");
  m.define(
      "def forward(self, xi, t):\n"
      "    return torch.exp(-0.5 * (xi * xi).sum(1, keepdim=True))\n");
  const std::string phi_path = (dir / "phi_only.pt").string();
  m.save(phi_path);
  auto vp = control::load_value_model(phi_path, 2);
  EXPECT_FALSE(vp->log_space());
  control::ValueGradientController cp("phi-only", vp, *lq.problem.features, lq.problem.sde.sigma());
  Eigen::MatrixXd Xs = X.col(1);
  Eigen::MatrixXd Us = cp.control(Xs, t);  // V = ½|ξ|²: u = −Wᵀξ
  Eigen::Vector3d expect(-6.0, -6.0, -0.5);
  EXPECT_LT((Us.col(0) - expect).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_THROW(cp.control(X, t), RuntimeFailure);
}

TEST(ValueModel, RejectsUnusableFiles) {
  auto dir = test::fresh_dir("bad_model");
  EXPECT_THROW(control::load_value_model((dir / "missing.pt").string(), 2), InputError);
  test::write_config(dir, "junk.pt", nlohmann::json::object());
  EXPECT_THROW(control::load_value_model((dir / "junk.pt").string(), 2), InputError);
  Lq3d lq;
  auto field = perturbed_field(2, lq.T(), torch::kFloat32);
  models::export_torchscript(field, (dir / "model.pt").string());
  try {
    control::load_value_model((dir / "model.pt").string(), 3, "--model");
    FAIL() << "k mismatch accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--model"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("k = 2"), std::string::npos) << e.what();
  }
}

TEST(ClosedLoop, ExactLqControllerAttainsTheRiccatiValue) {
  Lq3d lq;
  control::ZeroController zero(3);
  Eigen::Vector3d x0(1.0, 0.5, 1.0);  // ξ = (1.5, 1.0)
  control::ClosedLoopOptions o;
  o.rollouts = 20000;
  o.dt = 0.0025;
  o.T = lq.T();
  o.block = 500;
  auto res = control::simulate_closed_loop(lq.problem.sde, *lq.problem.features, lq.problem.cost,
                                           {lq.optimal.get(), &zero}, {x0}, o, lq.ctx);
  auto opt = control::cost_stats(res.sets[0].cost);
  auto z = control::cost_stats(res.sets[1].cost);
  const double V = lq.optimal->value(x0, 0.0);
  EXPECT_NEAR(opt.mean, V, 4 * opt.se) << "realised " << opt.mean << " +- " << opt.se << ", Riccati " << V;
  EXPECT_LT(opt.se, 0.01 * V);  // the test is sharp
  // Zero control is far worse, and the paired gap is resolved much more
  // sharply than the two costs' own standard errors.
  auto gap = control::paired_gap(res.sets[1].cost, res.sets[0].cost);
  EXPECT_GT(gap.pct, 50.0);
  EXPECT_GT(z.mean, opt.mean + 10 * (z.se + opt.se));
  EXPECT_NEAR(gap.diff, z.mean - opt.mean, 1e-9);
}

TEST(ClosedLoop, IndependentOfThreadsAndCommonNoise) {
  Lq3d lq;
  control::ZeroController zero(3);
  std::vector<Eigen::VectorXd> x0 = {Eigen::Vector3d(1.0, 0.5, 1.0), Eigen::Vector3d(-0.5, 0.2, 0.3)};
  control::ClosedLoopOptions o;
  o.rollouts = 150;
  o.dt = 0.05;
  o.T = lq.T();
  o.t0 = 0.5;
  o.block = 32;
  o.keep_paths = 3;
  RunContext one = lq.ctx, two = lq.ctx;
  two.threads = 2;
  auto a = control::simulate_closed_loop(lq.problem.sde, *lq.problem.features, lq.problem.cost,
                                         {lq.optimal.get(), &zero, lq.optimal.get()}, x0, o, one);
  auto b = control::simulate_closed_loop(lq.problem.sde, *lq.problem.features, lq.problem.cost,
                                         {lq.optimal.get(), &zero, lq.optimal.get()}, x0, o, two);
  EXPECT_EQ(a.summary.steps, 20);
  for (size_t c = 0; c < 3; ++c) EXPECT_EQ(a.sets[c].cost, b.sets[c].cost);
  EXPECT_EQ(a.sets[0].cost, a.sets[2].cost);  // the same noise for every controller
  auto g = control::paired_gap(a.sets[2].cost, a.sets[0].cost);
  EXPECT_EQ(g.diff, 0.0);
  EXPECT_EQ(g.pct_se, 0.0);
  ASSERT_EQ(a.sets[0].paths.size(), 3u);
  EXPECT_EQ(a.sets[0].paths[0].cols(), 21);
  EXPECT_NEAR(a.sets[0].paths[0](0, 0), 1.5, 1e-12);  // ξ_1(t0) of state 0
  RunContext other = lq.ctx;
  other.seed = 2;
  auto c = control::simulate_closed_loop(lq.problem.sde, *lq.problem.features, lq.problem.cost, {&zero}, x0, o, other);
  EXPECT_NE(c.sets[0].cost, a.sets[1].cost);
}

TEST(ClosedLoop, RejectsStatesOfTheWrongDimension) {
  Lq3d lq;
  control::ZeroController zero(3);
  control::ClosedLoopOptions o;
  o.T = lq.T();
  try {
    control::simulate_closed_loop(lq.problem.sde, *lq.problem.features, lq.problem.cost, {&zero},
                                  {Eigen::Vector3d(1, 1, 1), Eigen::Vector2d(1, 1)}, o, lq.ctx);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("control.initial_states[1]: expected 3 entries"), std::string::npos)
        << e.what();
  }
  o.dt = 0.07;
  EXPECT_THROW(control::simulate_closed_loop(lq.problem.sde, *lq.problem.features, lq.problem.cost, {&zero},
                                             {Eigen::Vector3d(1, 1, 1)}, o, lq.ctx),
               InputError);
}

TEST(PairedGap, DeltaMethodMatchesDirectFormula) {
  // Two states, paired costs: diff and pct by hand.
  std::vector<std::vector<double>> base = {{1, 2, 3, 4}, {2, 2, 4, 4}}, a = {{1.1, 2.3, 3.1, 4.5}, {2.2, 2.1, 4.4, 4.1}};
  auto g = control::paired_gap(a, base);
  const double d = ((0.1 + 0.3 + 0.1 + 0.5) / 4 + (0.2 + 0.1 + 0.4 + 0.1) / 4) / 2;
  EXPECT_NEAR(g.diff, d, 1e-12);
  EXPECT_NEAR(g.pct, 100 * d / 2.75, 1e-10);
  EXPECT_GT(g.pct_se, 0.0);
  auto s = control::cost_stats(base);
  EXPECT_NEAR(s.mean, 2.75, 1e-12);
  // var of state 0: 5/3, state 1: 4/3; se² = (5/3 + 4/3)/4/4.
  EXPECT_NEAR(s.se, std::sqrt((5.0 / 3 + 4.0 / 3) / 16), 1e-12);
}

TEST(Refine, ImportanceSamplingWithTheExactGuideBeatsNaive) {
  Lq3d lq;
  auto guide_v = control::riccati_value_model(*lq.riccati, lq.T());
  control::ValueGradientController guide("exact-guide", guide_v, *lq.problem.features, lq.problem.sde.sigma());
  control::RefineOptions o;
  o.naive_rollouts = {256, 1024};
  o.is_rollouts = {256, 1024};
  o.replications = 16;
  o.block = 256;
  const double dt = 0.02;
  Eigen::Vector3d x(1.0, 0.5, 1.0);
  auto r = control::refine_control(lq.problem.sde, *lq.problem.features, lq.problem.cost, guide, *lq.optimal, x, 0.3,
                                   lq.T(), dt, o, lq.ctx, 0);
  ASSERT_EQ(r.exact.size(), 2);
  // v* = −√α_i P_i ξ_i in whitened feature coordinates.
  for (int i = 0; i < 2; ++i) {
    const double alpha = i == 0 ? 2.0 : 1.0;
    const double xi = i == 0 ? 1.5 : 1.0;
    EXPECT_NEAR(r.exact[i], -std::sqrt(alpha) * lq.riccati->features()[size_t(i)].at_horizon(lq.T() - 0.3).P * xi, 1e-12);
  }
  EXPECT_LT(r.guide_err, 1e-12);
  EXPECT_EQ(r.steps, 60);
  EXPECT_EQ(r.window_steps, 1);
  const auto& is = r.importance;
  const auto& nv = r.naive;
  // With û = u* the weights are uniform in continuous time (S^u* = V(x, t)
  // pathwise); the Euler scheme with dt = 0.02 leaves a small spread.
  EXPECT_GT(is.ess_fraction, 0.8);
  EXPECT_LT(nv.ess_fraction, 0.1);
  // Paper's estimator under û = u*: unbiased up to 4 SE, spread ≈ sqrt(k/(N·window)).
  for (size_t j = 0; j < is.rollouts.size(); ++j) {
    const double se = is.sd[j] / std::sqrt(double(o.replications));
    EXPECT_LT(is.bias[j], 4 * se + 0.02) << "N = " << is.rollouts[j];
    const double expect_sd = std::sqrt(2.0 / (double(is.rollouts[j]) * dt));
    EXPECT_NEAR(is.sd[j], expect_sd, 0.4 * expect_sd) << "N = " << is.rollouts[j];
  }
  EXPECT_NEAR(is.sigma2, 2.0 / dt, 0.2 * 2.0 / dt);  // delta method: N·Var ≈ k / window
  // The naive estimate is far noisier at the same N, and so needs many more rollouts.
  EXPECT_GT(r.variance_ratio, 10.0);
  EXPECT_GT(nv.rmse.back(), 2 * is.rmse.back());
  // The control variate removes the constant-weight part of the noise: what
  // is left scales with the weights' relative variance, Var_cv/Var ≈ 1 − ESS.
  const double expect_ratio = std::sqrt(1.0 - is.ess_fraction);
  EXPECT_NEAR(is.rmse_cv.back() / is.rmse.back(), expect_ratio, 0.5 * expect_ratio);
  EXPECT_LT(is.rmse_cv.back(), 0.5 * is.rmse.back());
  EXPECT_GT(r.variance_ratio_cv, 100.0);
  ASSERT_EQ(r.fixed_error.size(), 2u);
}

TEST(Refine, FixedErrorInterpolation) {
  // Naive RMSE ∝ N^{-1/2}·10, IS RMSE ∝ N^{-1/2}: the naive sampler needs 100×.
  std::vector<int64_t> nn = {100, 1000, 10000, 100000}, in = {10, 100};
  std::vector<double> ne, ie;
  for (auto n : nn) ne.push_back(10.0 / std::sqrt(double(n)));
  for (auto n : in) ie.push_back(1.0 / std::sqrt(double(n)));
  auto p = control::fixed_error_points(nn, ne, in, ie);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0].how, "interpolated");
  EXPECT_NEAR(p[0].ratio, 100.0, 1e-6);
  EXPECT_NEAR(p[1].ratio, 100.0, 1e-6);
  EXPECT_NEAR(p[1].ratio_fit, 100.0, 1e-6);
  auto q = control::fixed_error_points({100, 1000}, {1.0, 0.3}, {10}, {0.01});
  EXPECT_EQ(q[0].how, "naive not reached: extrapolated");
  EXPECT_TRUE(std::isnan(q[0].ratio));
  EXPECT_NEAR(q[0].ratio_fit, 1000.0 * 900.0 / 10.0, 1e-6);
}

}  // namespace
}  // namespace pirl
