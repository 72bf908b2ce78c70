// PDE residuals: the jet + chain rule path against central finite
// differences of the same network, and the exact LQ solution through the
// same residual code.
#include <gtest/gtest.h>

#include "models/field.hpp"
#include "pde/lq_closed_form.hpp"
#include "pde/pde.hpp"

namespace pirl {
namespace {

using reduction::Fit1D;

reduction::ReducedModel model_3d(reduction::ProblemKind kind, double w) {
  reduction::ReducedModel m;
  m.problem = kind;
  m.features = {{Fit1D::constant_fit(2.0), Fit1D::affine_fit(1.0, 0.0)},
                {Fit1D::constant_fit(1.0), Fit1D::affine_fit(1.0, 0.0)}};
  systems::CostSpec c;
  if (kind == reduction::ProblemKind::value) {
    c.kind = systems::CostSpec::Kind::quadratic;
    c.weights = Eigen::Vector2d(w, w);
  } else {
    c.kind = systems::CostSpec::Kind::min_affine;
    c.C = -Eigen::Matrix2d::Identity();
    c.d = Eigen::Vector2d(4, 4);
  }
  m.cost = systems::FeatureCost(c);
  return m;
}

TEST(FitTorch, MatchesFit1D) {
  Fit1D tab;
  tab.kind = Fit1D::Kind::table;
  tab.grid = {0.0, 1.0, 3.0};
  tab.values = {1.0, 2.0, -1.0};
  auto x = torch::tensor({-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0}, torch::kFloat64);
  for (const Fit1D& f : {tab, Fit1D::constant_fit(0.7), Fit1D::affine_fit(-2.0, 0.3)}) {
    auto y = pde::fit_torch(f, x);
    for (int64_t i = 0; i < x.size(0); ++i)
      EXPECT_NEAR(y[i].item<double>(), f(x[i].item<double>()), 1e-14) << f.describe() << " at " << x[i].item<double>();
  }
}

// Residual from the autograd jet vs the same formula with central-difference
// derivatives of field->forward, float64.
void check_against_fd(models::OutputTransform out, reduction::ProblemKind kind, pde::ResidualScale scale) {
  models::FieldOptions fo;
  fo.k = 2;
  fo.lower = {1.0, 1.0, 0.0};
  fo.upper = {2.0, 2.0, 1.5};
  fo.output = out;
  fo.T = 1.5;
  fo.seed = 11;
  fo.terminal.kind = models::TerminalCost::Kind::quadratic;
  fo.terminal.weights = {0.05, 0.05};
  models::PinnField field(fo);
  field->to(torch::kFloat64);
  auto m = model_3d(kind, 0.05);
  m.features[0].alpha = Fit1D::affine_fit(0.5, 1.0);  // α varies from point to point
  pde::FeaturePde p(m);

  const int64_t n = 25;
  auto opts = torch::TensorOptions().dtype(torch::kFloat64);
  auto xi = 1.0 + torch::rand({n, 2}, opts);
  auto t = 0.1 + 1.3 * torch::rand({n, 1}, opts);
  auto c = p.coefficients(xi);
  auto R = p.residual(field->jet(xi, t), c, scale);
  // The generator's jet (u_gen = L u, one stream in the fused jet, with no
  // first-order stream along t) gives the same residual, by autograd and by
  // the fused jet.
  std::vector<std::pair<std::string, models::JetFunction>> fns = {{"autograd", models::mlp_jet_autograd}};
  if (models::fused_jet_available())
    fns.push_back({"jet", models::jet_function(models::Derivatives::jet, field->net()->options(), 2, nullptr)});
  for (const auto& [name, fn] : fns) {
    auto jw = p.jet(field, xi, t, fn, c);
    EXPECT_FALSE(jw.u_xx.defined());
    EXPECT_FALSE(jw.u_t.defined());
    ASSERT_TRUE(jw.u_gen.defined());
    EXPECT_EQ(jw.u_gen.sizes(), (std::vector<int64_t>{n, 1}));
    EXPECT_EQ(jw.u_x.sizes(), (std::vector<int64_t>{n, 2}));
    auto Rw = p.residual(jw, c, scale);
    EXPECT_LT((Rw - R).abs().max().item<double>(), 1e-12 * R.abs().max().item<double>())
        << name << " " << enum_name(out) << " " << enum_name(scale);
  }

  torch::NoGradGuard g;
  const double h = 1e-4;
  auto u = field->forward(xi, t);
  models::FieldJet fd;
  fd.u = u;
  fd.u_t = (field->forward(xi, t + h) - field->forward(xi, t - h)) / (2 * h);
  std::vector<torch::Tensor> ux, uxx;
  for (int i = 0; i < 2; ++i) {
    auto e = torch::zeros({1, 2}, opts);
    e[0][i] = h;
    auto up = field->forward(xi + e, t), um = field->forward(xi - e, t);
    ux.push_back((up - um) / (2 * h));
    uxx.push_back((up - 2 * u + um) / (h * h));
  }
  fd.u_x = torch::cat(ux, 1);
  fd.u_xx = torch::cat(uxx, 1);
  auto Rfd = p.residual(fd, c, scale);  // g undefined: the log form divides by u
  double err = (R - Rfd).abs().max().item<double>();
  double mag = R.abs().max().item<double>();
  EXPECT_LT(err, 1e-6) << enum_name(out) << " " << enum_name(scale) << " |R| max " << mag;
  EXPECT_GT(mag, 1e-3);  // a random network is far from a solution: the test has teeth
}

TEST(Residual, ValueExpMatchesFiniteDifferences) {
  check_against_fd(models::OutputTransform::value_exp, reduction::ProblemKind::value, pde::ResidualScale::plain);
  check_against_fd(models::OutputTransform::value_exp, reduction::ProblemKind::value, pde::ResidualScale::log);
}

TEST(Residual, IdentityMatchesFiniteDifferences) {
  check_against_fd(models::OutputTransform::identity, reduction::ProblemKind::value, pde::ResidualScale::plain);
}

TEST(Residual, SafetyMatchesFiniteDifferences) {
  check_against_fd(models::OutputTransform::safety_linear, reduction::ProblemKind::safety, pde::ResidualScale::plain);
}

// The exact LQ solution, written in torch ops, differentiated by autograd and
// fed through FeaturePde::residual: zero to rounding, for both scalings.
TEST(Residual, ExactLqSolutionIsZero) {
  const double T = 1.5, w = 0.5;
  std::vector<test::ScalarLq> f = {{1.0, 2.0, w, w}, {1.0, 1.0, w, w}};
  pde::FeaturePde p(model_3d(reduction::ProblemKind::value, w));
  auto opts = torch::TensorOptions().dtype(torch::kFloat64);
  auto xi = (1.0 + torch::rand({40, 2}, opts)).requires_grad_(true);
  auto t = (1.5 * torch::rand({40, 1}, opts)).requires_grad_(true);
  auto V = test::lq_value_v(f[0], xi.narrow(1, 0, 1), T - t) + test::lq_value_v(f[1], xi.narrow(1, 1, 1), T - t);
  auto phi = torch::exp(-V);
  models::FieldJet j;
  j.u = phi;
  auto gx = torch::autograd::grad({phi.sum()}, {xi}, {}, true, true)[0];
  j.u_t = torch::autograd::grad({phi.sum()}, {t}, {}, true, true)[0];
  j.u_x = gx;
  std::vector<torch::Tensor> cols;
  for (int i = 0; i < 2; ++i) cols.push_back(torch::autograd::grad({gx.select(1, i).sum()}, {xi}, {}, true, true)[0].select(1, i));
  j.u_xx = torch::stack(cols, 1);
  auto c = p.coefficients(xi.detach());
  auto Rp = p.residual(j, c, pde::ResidualScale::plain);
  auto Rl = p.residual(j, c, pde::ResidualScale::log);
  EXPECT_LT(Rp.abs().max().item<double>(), 1e-12);
  EXPECT_LT(Rl.abs().max().item<double>(), 1e-10);
  // Sanity: a wrong coefficient is detected (α₁ = 2 replaced by 1).
  c.alpha.select(1, 0).fill_(1.0);
  EXPECT_GT(p.residual(j, c, pde::ResidualScale::log).abs().max().item<double>(), 1e-2);
}

// The FD survival solver used as a reference elsewhere, against the closed
// form erf((b − ξ₀)/√(2αt)) for zero drift.
TEST(Residual, SurvivalReferenceMatchesClosedForm) {
  auto s = test::survival_fd(0.0, 1.0, 0.0, -8.0, 801, 1e-3, {0.5, 1.0});
  for (double x0 : {-0.5, -1.0, -2.0})
    EXPECT_NEAR(s.at(1, x0), std::erf(-x0 / std::sqrt(2.0 * 1.0)), 2e-4) << x0;
}

}  // namespace
}  // namespace pirl
