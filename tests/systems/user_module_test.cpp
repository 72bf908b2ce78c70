// Problems written by the user as scripted torch modules (systems/user_module.hpp):
// the Python round trip, validation at load, the reduction through user code
// against hand derivations, the degenerate boundary ξ = ‖x‖² ≥ 0, and the
// full-dimensional Monte Carlo with user dynamics.
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "io/config.hpp"
#include "io/problem.hpp"
#include "reference/fd.hpp"
#include "sampling/sampler.hpp"
#include "support/test_support.hpp"
#include "systems/user_module.hpp"

namespace pirl {
namespace {

std::string own(const std::string& file) { return test::source_path("experiments/own/" + file); }
std::string bad(const std::string& file) { return test::source_path("tests/data/own/" + file); }

// The radial example's config (experiments/own/radial.json) with the module and dimension given.
nlohmann::json radial_config(const std::string& module, int n, double s) {
  nlohmann::json j = test::read_json(own("radial.json"));
  j["module"] = module;
  j["system"]["dim"] = n;
  j["system"]["sigma"] = {{"scalar", s}};
  j["evaluate"].erase("full_check");
  return j;
}

io::Problem problem_of(const nlohmann::json& j) {
  const io::ExperimentConfig cfg = io::parse_config(j, "inline");
  RunContext ctx;
  ctx.seed = 3;
  return io::build_problem(cfg, ctx);
}

double h(double xi) { return 1.0 / (1.0 + xi) + 0.25; }    // experiments/own/problems.py
double s_of(double xi) { return 0.1 + 0.05 * std::tanh(xi); }

// α and αβ of feature 1 against the hand derivation, on [0, 6] (the
// Chebyshev span: the grid [0, 3] widened by one width, clipped at 0).
template <class Alpha, class Drift>
void expect_coefficients(const reduction::ReducedModel& m, Alpha alpha, Drift drift, double tol) {
  ASSERT_EQ(m.k(), 1);
  for (int q = 0; q <= 60; ++q) {
    const double xi = 0.1 * q;
    EXPECT_NEAR(m.features[0].alpha(xi), alpha(xi), tol * (1.0 + std::abs(alpha(xi)))) << "alpha at xi = " << xi;
    EXPECT_NEAR(m.features[0].drift(xi), drift(xi), tol * (1.0 + std::abs(drift(xi)))) << "alpha*beta at xi = " << xi;
  }
}

TEST(UserReduction, RadialDriftRecoversTheHandDerivation) {
  // f = −h(‖x‖²) x, σ = s I, ξ = ‖x‖²: α = 4s²ξ, αβ = n s² − 2ξ h(ξ).
  const int n = 100;
  const double s = 0.1;
  io::Problem p = problem_of(radial_config(own("radial.pt"), n, s));
  EXPECT_TRUE(p.model().exact);
  EXPECT_EQ(p.model().features[0].alpha.kind, reduction::Fit1D::Kind::affine);
  EXPECT_EQ(p.model().features[0].drift.kind, reduction::Fit1D::Kind::chebyshev);
  EXPECT_EQ(p.model().features[0].lower, 0.0);
  expect_coefficients(
      p.model(), [&](double xi) { return 4 * s * s * xi; }, [&](double xi) { return n * s * s - 2 * xi * h(xi); },
      1e-8);
}

TEST(UserReduction, TenThousandDimensionsTakeTwoHessianProductsPerState) {
  // The same family at n = 10,000 (s = 0.01: n s² = 1): the diagonal-Hessian
  // probe keeps the cost O(n) per state, and σ = sI is never a dense matrix.
  const int n = 10000;
  const double s = 0.01;
  io::Problem p = problem_of(radial_config(own("radial_10k.pt"), n, s));
  EXPECT_TRUE(p.model().exact);
  expect_coefficients(
      p.model(), [&](double xi) { return 4 * s * s * xi; }, [&](double xi) { return n * s * s - 2 * xi * h(xi); },
      1e-8);
  EXPECT_LT(p.reduction.wall_s, 10.0);
}

TEST(UserReduction, StateDependentDiagonalSigma) {
  // σ(x) = s(‖x‖²) I returned as its diagonal [N, n]: α = 4 s(ξ)² ξ, αβ = n s(ξ)² − 2ξ h(ξ).
  nlohmann::json j = radial_config(own("radial_sigma.pt"), 100, 0.1);
  j["system"]["sigma"] = {{"type", "module"}};
  io::Problem p = problem_of(j);
  EXPECT_TRUE(p.model().exact);
  EXPECT_TRUE(p.sde.sigma().state_dependent());
  EXPECT_TRUE(p.sde.sigma().diagonal_form());
  expect_coefficients(
      p.model(), [&](double xi) { return 4 * s_of(xi) * s_of(xi) * xi; },
      [&](double xi) { return 100 * s_of(xi) * s_of(xi) - 2 * xi * h(xi); }, 1e-8);
}

TEST(UserReduction, StateDependentDenseSigmaAlongItsColumns) {
  // σ(x) = s(‖x‖²) R(x) [N, 3, 3] with R a rotation: σσᵀ = s² I, so the same
  // formulas with n = 3, through the Hessian products along σ's columns.
  nlohmann::json j = radial_config(own("rotating_sigma.pt"), 3, 0.1);
  j["system"]["sigma"] = {{"type", "module"}};
  io::Problem p = problem_of(j);
  EXPECT_TRUE(p.model().exact);
  EXPECT_FALSE(p.sde.sigma().diagonal_form());
  EXPECT_EQ(p.sde.noise_dim(), 3);
  expect_coefficients(
      p.model(), [&](double xi) { return 4 * s_of(xi) * s_of(xi) * xi; },
      [&](double xi) { return 3 * s_of(xi) * s_of(xi) - 2 * xi * h(xi); }, 1e-8);
}

TEST(UserReduction, AnisotropicDriftFailsAssumptionOne) {
  io::Problem p = problem_of(radial_config(own("anisotropic.pt"), 100, 0.1));
  EXPECT_FALSE(p.model().exact);
  ASSERT_FALSE(p.reduction.notes.empty());
  EXPECT_NE(p.reduction.notes[0].find("a*b varies on level sets"), std::string::npos) << p.reduction.notes[0];
  EXPECT_GT(p.reduction.features[0].spread_drift, 0.1);
  EXPECT_LT(p.reduction.features[0].spread_a, 1e-9);  // α = 4s²ξ still holds
}

TEST(UserModule, PythonScriptWritesTheCommittedModules) {
  // The committed .pt files are what experiments/own/problems.py writes with
  // the Debian python3-torch, and LibTorch 1.13 reads them back.
  if (std::system("/usr/bin/python3 -c 'import torch' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 with torch is not installed";
  const auto dir = test::fresh_dir("user_module_py");
  const std::string cmd = "/usr/bin/python3 " + own("problems.py") + " " + dir.string() + " > " +
                          (dir / "log.txt").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << test::read_text(dir / "log.txt");
  for (const char* name : {"radial", "radial_sigma", "rotating_sigma", "anisotropic"}) {
    auto fresh = systems::UserModule::open((dir / (std::string(name) + ".pt")).string(), "test");
    auto committed = systems::UserModule::open(own(std::string(name) + ".pt"), "test");
    const int n = std::string(name) == "rotating_sigma" ? 3 : 100;
    torch::manual_seed(0);
    const at::Tensor X = torch::randn({8, n}, torch::kFloat64);
    for (const char* m : {"drift", "features"})
      EXPECT_TRUE(torch::equal(fresh->call(m, X), committed->call(m, X))) << name << "." << m;
    const at::Tensor XI = committed->call("features", X);
    for (const char* m : {"running_cost", "terminal_cost", "barrier"})
      EXPECT_TRUE(torch::equal(fresh->call(m, XI), committed->call(m, XI))) << name << "." << m;
    if (fresh->has("sigma")) EXPECT_TRUE(torch::equal(fresh->call("sigma", X), committed->call("sigma", X))) << name;
  }
}

// ---------------------------------------------------------------- validation

// A config on tests/data/own/good.pt with one module swapped in; `pirl run`
// must refuse it with exit 2, this exact message and nothing written.
void expect_refused(const std::string& module, const std::string& message, const std::string& tag,
                    const std::function<void(nlohmann::json&)>& edit = {}) {
  const auto dir = test::fresh_dir("user_module_bad_" + tag);
  nlohmann::json j = radial_config(bad(module), 4, 0.1);
  j["system"]["sigma"] = {{"type", "module"}};
  if (edit) edit(j);
  const std::string cfg = test::write_config(dir, "c.json", j);
  const auto out = dir / "out";
  const test::CliResult r = test::run_pirl({"run", cfg, "--out", out.string(), "-q"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find(message), std::string::npos) << "expected: " << message << "\ngot: " << r.err;
  EXPECT_FALSE(std::filesystem::exists(out)) << "a refused run wrote " << out;
}

TEST(UserModuleValidation, EveryErrorClassHasItsMessage) {
  const std::string d = test::source_path("tests/data/own/");
  expect_refused("wrong_drift_shape.pt",
                 "system.drift: \"" + d + "wrong_drift_shape.pt\": drift(x) returned shape [4, 3] for a probe batch "
                 "[4, 4], expected [4, 4] ([N, n], n = system.dim = 4)",
                 "shape");
  expect_refused("float32_sigma.pt",
                 "system.sigma: \"" + d + "float32_sigma.pt\": sigma(x) returned Float, expected Double (compute in "
                 "the input's dtype)",
                 "dtype");
  expect_refused("nan_features.pt",
                 "features: \"" + d + "nan_features.pt\": features(x) returned a non-finite value at index [",
                 "nan");
  expect_refused("throwing_cost.pt",
                 "cost: \"" + d + "throwing_cost.pt\": running_cost(xi) fails on a probe batch [3, 1]: "
                 "The following operation failed in the TorchScript interpreter.",
                 "throws");
  expect_refused("no_terminal.pt",
                 "cost: \"" + d + "no_terminal.pt\" has no method terminal_cost(xi); define it on the module "
                 "(decorate it with @torch.jit.export)",
                 "missing", [](nlohmann::json& j) { j["system"]["sigma"] = {{"scalar", 0.1}}; });
  expect_refused("not_torchscript.pt",
                 "module: \"" + d + "not_torchscript.pt\" is not a TorchScript module (write it with "
                 "torch.jit.script(module).save(path))",
                 "format");
  expect_refused("good.pt",
                 "system.drift.type: \"module\" needs the config's top-level \"module\": the TorchScript file of "
                 "the problem module (see docs/own_problem.md)",
                 "nomodule", [](nlohmann::json& j) { j.erase("module"); });
}

TEST(UserModuleValidation, AMethodThatThrowsAtRunTimeIsALocatedFailureAndLeavesNothing) {
  // The cost passes the probe (ξ on the grid [0, 3]) and fails beyond ξ = 4,
  // which the reference's far field reaches: exit 1, the file and method
  // named, and no run directory.
  const auto dir = test::fresh_dir("user_module_late");
  nlohmann::json j = radial_config(bad("cost_fails_later.pt"), 4, 0.1);
  const std::string cfg = test::write_config(dir, "c.json", j);
  const auto out = dir / "out";
  const test::CliResult r = test::run_pirl({"run", cfg, "--out", out.string(), "-q"});
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("problem module \"" + bad("cost_fails_later.pt") + "\": running_cost(xi) failed on a batch of"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("running_cost: xi > 4 is outside the model"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST(UserModuleValidation, RunRefusesAFailingAssumptionOneUnlessAllowed) {
  const auto dir = test::fresh_dir("user_module_inexact");
  nlohmann::json j = radial_config(own("anisotropic.pt"), 100, 0.1);
  const auto out = dir / "out";
  const test::CliResult r = test::run_pirl({"run", test::write_config(dir, "c.json", j), "--out", out.string(), "-q"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("reduction: Assumption 1 fails for these features (feature 1: a*b varies on level sets"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("set reduction.allow_inexact = true"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

// ---------------------------------------------------------------- the degenerate boundary

// A squared-Bessel-type process with affine coefficients, α = 4s²ξ and
// αβ = a − bξ (ξ = ‖x‖² of an OU process: a = n s², b = 2θ), and r = r_T = cξ:
// φ(ξ, τ) = exp(−A(τ) − B(τ) ξ) with B' = c − bB − 2s²B², B(0) = c and
// A' = aB, A(0) = 0 (the affine transform), integrated by RK4.
double affine_phi(double xi, double tau, double s, double a, double b, double c) {
  double A = 0.0, B = c;
  const int steps = 20000;
  const double h = tau / steps;
  auto fB = [&](double B) { return c - b * B - 2 * s * s * B * B; };
  for (int i = 0; i < steps; ++i) {
    const double k1 = fB(B), k2 = fB(B + 0.5 * h * k1), k3 = fB(B + 0.5 * h * k2), k4 = fB(B + h * k3);
    const double l1 = a * B, l2 = a * (B + 0.5 * h * k1), l3 = a * (B + 0.5 * h * k2), l4 = a * (B + h * k3);
    B += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
    A += h / 6 * (l1 + 2 * l2 + 2 * l3 + l4);
  }
  return std::exp(-A - B * xi);
}

reduction::ReducedModel bessel_model(double s, double a, double b, double c) {
  reduction::ReducedModel m;
  reduction::ReducedFeature f;
  f.alpha = reduction::Fit1D::affine_fit(4 * s * s, 0.0);
  f.drift = reduction::Fit1D::affine_fit(-b, a);
  f.lower = 0.0;
  m.features.push_back(f);
  systems::CostSpec cs;
  cs.kind = systems::CostSpec::Kind::min_affine;  // one piece: r = r_T = cξ
  cs.C = Eigen::MatrixXd::Constant(1, 1, c);
  cs.d = Eigen::VectorXd::Zero(1);
  m.cost = systems::FeatureCost(cs);
  m.exact = true;
  return m;
}

TEST(DegenerateBoundary, FiniteDifferencesNeedNoBoundaryDataAtZero) {
  const double s = 0.1, a = 1.0, b = 1.0, c = 0.4, T = 1.0;
  const auto model = bessel_model(s, a, b, c);
  reference::ReferenceOptions ro;
  ro.method = reference::ReferenceMethod::fd;
  // Near ξ = 0 the drift dominates (cell Péclet number > 2) and is upwinded,
  // so the scheme is first order there: 3e-4 at 401 points, 1.3e-4 at 801.
  ro.fd_points = 801;
  const auto sol = reference::solve_fd(model, T, {{0.0, 3.0}}, {0.0, 0.5}, ro);
  EXPECT_EQ(sol->summary().fd_domain[0].first, 0.0);  // the domain includes the boundary itself
  for (double xi : {0.0, 0.01, 0.1, 0.5, 1.0, 2.0, 3.0})
    for (double t : {0.0, 0.5}) {
      const double ex = affine_phi(xi, T - t, s, a, b, c);
      EXPECT_NEAR(sol->value(Eigen::VectorXd::Constant(1, xi), t), ex, 2e-4 * ex) << "xi = " << xi << ", t = " << t;
    }
}

TEST(DegenerateBoundary, ReducedPathsStayInRangeAndAgreeWithTheExactValue) {
  // From ξ₀ = 0 and nearby, with few paths per point, the reflected Euler
  // scheme is unbiased within 4 standard errors of the exact affine value.
  const double s = 0.1, a = 1.0, b = 1.0, c = 0.4, T = 1.0;
  const auto model = bessel_model(s, a, b, c);
  sampling::SimulateOptions so;
  so.paths = 20000;
  so.dt_sim = 0.002;
  RunContext ctx;
  ctx.seed = 11;
  ctx.threads = 2;
  std::vector<Eigen::VectorXd> starts = {Eigen::VectorXd::Constant(1, 0.0), Eigen::VectorXd::Constant(1, 0.05),
                                         Eigen::VectorXd::Constant(1, 1.0)};
  const auto d = sampling::simulate_reduced(model, reduction::ProblemKind::value, T, starts, {0.0, 0.5}, so, ctx);
  ASSERT_EQ(d.rows.size(), 6u);
  for (const auto& r : d.rows) {
    const double ex = affine_phi(r.xi[0], T - r.t, s, a, b, c);
    EXPECT_LT(std::abs(r.value - ex), 4 * r.stderr_value + 1e-3 * ex)  // + the O(dt) weak error
        << "xi = " << r.xi[0] << ", t = " << r.t << ": " << r.value << " vs " << ex << " (SE " << r.stderr_value << ")";
  }
}

// ---------------------------------------------------------------- full-dimensional Monte Carlo

TEST(UserDynamics, FullMonteCarloIsThreadIndependentAndMatchesTheReference) {
  const io::ExperimentConfig cfg = io::parse_config(radial_config(own("radial.pt"), 100, 0.1), "inline");
  RunContext ctx;
  ctx.seed = 5;
  io::Problem p = io::build_problem(cfg, ctx);
  sampling::SimulateOptions so = cfg.simulate;
  so.mode = sampling::SimulateMode::full;
  so.paths = 512;
  std::vector<Eigen::VectorXd> x0;
  for (double xi : {0.0, 1.0, 2.5}) x0.push_back(p.features->lift(Eigen::VectorXd::Constant(1, xi)));
  ctx.threads = 1;
  const auto d1 = sampling::simulate_full(p.sde, *p.features, p.cost, cfg.problem.kind, cfg.problem.T, x0, {0.0, 0.5}, so, ctx);
  ctx.threads = 2;
  const auto d2 = sampling::simulate_full(p.sde, *p.features, p.cost, cfg.problem.kind, cfg.problem.T, x0, {0.0, 0.5}, so, ctx);
  ASSERT_EQ(d1.rows.size(), d2.rows.size());
  reference::ReferenceOptions ro;
  const auto truth = reference::solve_fd(p.model(), cfg.problem.T, cfg.grid.xi, {0.0, 0.5}, ro);
  for (size_t i = 0; i < d1.rows.size(); ++i) {
    EXPECT_EQ(d1.rows[i].value, d2.rows[i].value) << i;  // bit-identical
    EXPECT_EQ(d1.rows[i].stderr_value, d2.rows[i].stderr_value) << i;
    const double ex = truth->value(Eigen::Map<const Eigen::VectorXd>(d1.rows[i].xi.data(), 1), d1.rows[i].t);
    EXPECT_LT(std::abs(d1.rows[i].value - ex), 4 * d1.rows[i].stderr_value + 2e-3 * ex) << i;
  }
}

// ---------------------------------------------------------------- safety with a module barrier

TEST(UserSafety, ModuleBarrierMonteCarloMatchesFiniteDifferences) {
  // P(‖x‖² stays below 2.5) for the radial system (a sphere in x): the
  // reduced sampler with the bridge correction (ν = b'(ξ)² α(ξ), b' by
  // central differences) against finite differences cut at the barrier.
  nlohmann::json j = test::read_json(own("radial_safety.json"));
  j["module"] = own("radial.pt");
  j["evaluate"].erase("full_check");
  const io::ExperimentConfig cfg = io::parse_config(j, "inline");
  RunContext ctx;
  ctx.seed = 9;
  ctx.threads = 2;
  io::Problem p = io::build_problem(cfg, ctx);
  reference::ReferenceOptions ro = cfg.reference;
  const auto truth = reference::solve_fd(p.model(), cfg.problem.T, cfg.grid.xi, {0.5, 1.0}, ro);
  EXPECT_NEAR(truth->summary().fd_domain[0].second, 2.5, 1e-9);  // the domain ends at the barrier
  sampling::SimulateOptions so = cfg.simulate;
  so.paths = 4000;
  std::vector<Eigen::VectorXd> starts;
  for (double xi : {0.0, 1.0, 2.0, 2.3}) starts.push_back(Eigen::VectorXd::Constant(1, xi));
  const auto d = sampling::simulate_reduced(p.model(), cfg.problem.kind, cfg.problem.T, starts, {0.5, 1.0}, so, ctx);
  double worst = 0.0;
  for (const auto& r : d.rows) {
    const double ex = truth->value(Eigen::Map<const Eigen::VectorXd>(r.xi.data(), 1), r.t);
    worst = std::max(worst, std::abs(r.value - ex));
    EXPECT_LT(std::abs(r.value - ex), 4 * r.stderr_value + 1e-3) << "xi = " << r.xi[0] << ", t = " << r.t << ": " << r.value
                                                                  << " vs " << ex;
  }
  EXPECT_GT(1.0 - truth->value(Eigen::VectorXd::Constant(1, 2.3), 1.0), 0.1);  // a real risk near the barrier
}

}  // namespace
}  // namespace pirl
