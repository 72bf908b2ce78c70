// The comparison-theorem reduction against the paper's systems and
// closed-form nonlinear examples.
#include <gtest/gtest.h>

#include "io/config.hpp"
#include "reduction/reduce.hpp"
#include "support/test_support.hpp"
#include "systems/features.hpp"
#include "systems/linear_operator.hpp"
#include "systems/sde.hpp"

namespace pirl {
namespace {

reduction::ReductionSummary reduce_config(const io::ExperimentConfig& cfg,
                                          reduction::ReductionOptions opt) {
  bool safety = cfg.problem.kind == reduction::ProblemKind::safety;
  auto sde = systems::Sde::from_options(cfg.system, safety);
  auto f = systems::make_features(cfg.features, cfg.n());
  RunContext ctx;
  ctx.seed = 7;
  return reduction::reduce(sde, *f, systems::FeatureCost(cfg.cost), cfg.problem.kind, cfg.grid.xi, opt, ctx);
}

TEST(Reduce, Paper3dClosedForm) {
  auto cfg = io::load_config(test::source_path("experiments/value_3d.json"));
  auto s = reduce_config(cfg, cfg.reduction);
  EXPECT_EQ(s.method, "closed_form");
  ASSERT_EQ(s.model.k(), 2);
  EXPECT_TRUE(s.model.exact);
  const auto& f1 = s.model.features[0];
  const auto& f2 = s.model.features[1];
  EXPECT_EQ(f1.alpha.kind, reduction::Fit1D::Kind::constant);
  EXPECT_NEAR(f1.alpha.value, 2.0, 1e-12);
  EXPECT_NEAR(f2.alpha.value, 1.0, 1e-12);
  EXPECT_EQ(f1.drift.kind, reduction::Fit1D::Kind::affine);
  EXPECT_NEAR(f1.drift.slope, 1.0, 1e-12);
  EXPECT_NEAR(f1.drift.intercept, 0.0, 1e-12);
  EXPECT_NEAR(f2.drift.slope, 1.0, 1e-12);
  EXPECT_LT(s.model.cross_diffusion, 1e-12);
}

TEST(Reduce, Paper3dAutogradMatchesClosedForm) {
  auto cfg = io::load_config(test::source_path("experiments/value_3d.json"));
  auto opt = cfg.reduction;
  opt.method = reduction::ReductionOptions::Method::autograd;
  auto s = reduce_config(cfg, opt);
  EXPECT_EQ(s.method, "autograd");
  EXPECT_TRUE(s.model.exact);
  EXPECT_NEAR(s.model.features[0].alpha(1.5), 2.0, 1e-10);
  EXPECT_NEAR(s.model.features[1].alpha(1.5), 1.0, 1e-10);
  EXPECT_NEAR(s.model.features[0].drift(1.7), 1.7, 1e-9);
  EXPECT_NEAR(s.model.features[1].drift(1.3), 1.3, 1e-9);
}

TEST(Reduce, Paper1000dPrintedA) {
  auto cfg = io::load_config(test::source_path("experiments/value_1000d.json"));
  auto s = reduce_config(cfg, cfg.reduction);
  EXPECT_TRUE(s.model.exact);
  for (int i = 0; i < 2; ++i) {
    const auto& f = s.model.features[size_t(i)];
    EXPECT_EQ(f.alpha.kind, reduction::Fit1D::Kind::constant);
    EXPECT_NEAR(f.alpha.value, 500.0, 1e-9);
    EXPECT_EQ(f.drift.kind, reduction::Fit1D::Kind::affine);
    EXPECT_NEAR(f.drift.slope, 1.1, 1e-9);
    EXPECT_NEAR(f.drift.intercept, 0.0, 1e-9);
    EXPECT_LT(s.features[size_t(i)].closed_form_residual, 1e-12);
    EXPECT_LT(s.features[size_t(i)].spread_drift, 1e-9);
  }
}

io::ExperimentConfig nonlinear_config(const std::string& drift, int n) {
  nlohmann::json j = {
      {"problem", {{"type", "value"}, {"T", 1.0}}},
      {"system", {{"dim", n}, {"drift", {{"type", drift}}}, {"sigma", {{"scalar", 1.0}}}}},
      {"features", {{"type", "squared_norm"}, {"ranges", {{0, n - 1}}}}},
      {"cost", {{"type", "quadratic"}, {"weights", {1.0}}}},
      {"grid", {{"xi", {{{"min", 0.5}, {"max", 4.0}, {"step", 0.5}}}}, {"t", {{"min", 0}, {"max", 1}, {"step", 0.5}}}}}};
  if (drift == "linear") {
    std::vector<std::vector<double>> r(size_t(n), std::vector<double>(size_t(n), 0.0));
    for (int i = 0; i < n; ++i) r[size_t(i)][size_t(i)] = -1.0;
    j["system"]["drift"]["A"] = {{"dense", r}};
  }
  return io::parse_config(j, "inline");
}

// dx = -x dt + dw with p(x) = ||x||²: a = 4ξ and a·b = n - 2ξ exactly.
TEST(Reduce, SquaredNormOfOrnsteinUhlenbeckIsExact) {
  const int n = 6;
  auto cfg = nonlinear_config("linear", n);
  auto s = reduce_config(cfg, cfg.reduction);
  EXPECT_EQ(s.method, "autograd");
  EXPECT_TRUE(s.model.exact) << (s.notes.empty() ? "" : s.notes[0]);
  const auto& f = s.model.features[0];
  ASSERT_EQ(f.alpha.kind, reduction::Fit1D::Kind::affine);
  EXPECT_NEAR(f.alpha.slope, 4.0, 1e-9);
  EXPECT_NEAR(f.alpha.intercept, 0.0, 1e-9);
  ASSERT_EQ(f.drift.kind, reduction::Fit1D::Kind::affine);
  EXPECT_NEAR(f.drift.slope, -2.0, 1e-9);
  EXPECT_NEAR(f.drift.intercept, double(n), 1e-9);
  // β = (n - 2ξ) / (4ξ) at ξ = 2.
  EXPECT_NEAR(f.drift(2.0) / f.alpha(2.0), (n - 4.0) / 8.0, 1e-9);
  for (const auto& l : s.features[0].levels) EXPECT_LT(l.projection_err, 1e-10);
}

// dx = -x³ dt + dw with p(x) = ||x||²: A p = n - 2Σx⁴ is not a function of ||x||².
TEST(Reduce, SquaredNormOfCubicDriftIsFlaggedNotExact) {
  auto cfg = nonlinear_config("cubic", 4);
  auto s = reduce_config(cfg, cfg.reduction);
  EXPECT_FALSE(s.model.exact);
  EXPECT_LT(s.features[0].spread_a, 1e-9);   // a = 4ξ still holds
  EXPECT_GT(s.features[0].spread_drift, 0.1);  // the drift varies on level sets
  ASSERT_FALSE(s.notes.empty());
}

TEST(Reduce, UnequalColumnSumsBreakTheSumFeature) {
  auto cfg2 = io::load_config(test::source_path("experiments/value_3d.json"),
                              {"system.drift.A.dense=[[1,0,1],[0,2,-1],[0,0,1]]"});
  auto s = reduce_config(cfg2, cfg2.reduction);
  EXPECT_FALSE(s.model.exact);
  EXPECT_GT(s.features[0].closed_form_residual, 0.1);
}

TEST(Reduce, FitFunctionChoosesSimplestKind) {
  std::vector<double> x = {0, 1, 2, 3};
  auto c = reduction::fit_function(x, {2, 2, 2, 2}, reduction::ReductionOptions::Fit::automatic, 1e-9);
  EXPECT_EQ(c.kind, reduction::Fit1D::Kind::constant);
  auto a = reduction::fit_function(x, {1, 3, 5, 7}, reduction::ReductionOptions::Fit::automatic, 1e-9);
  EXPECT_EQ(a.kind, reduction::Fit1D::Kind::affine);
  EXPECT_NEAR(a.slope, 2.0, 1e-12);
  auto t = reduction::fit_function(x, {0, 1, 4, 9}, reduction::ReductionOptions::Fit::automatic, 1e-9);
  ASSERT_EQ(t.kind, reduction::Fit1D::Kind::table);
  EXPECT_NEAR(t(1.5), 2.5, 1e-12);
  EXPECT_NEAR(t(4.0), 14.0, 1e-12);  // linear extrapolation
}

// A banded drift's diagonal: one number for every block, or one per block; the
// parser always stores one entry per block, and a spec built by hand with the
// wrong count is refused rather than read past its end.
TEST(LinearOperator, BandedBlocksTakeOneDiagonalOrOnePerBlock) {
  const std::string path = std::string(PIRL_SOURCE_DIR) + "/experiments/features_20d.json";
  const auto per_block = io::load_config(path).system.drift.A;
  ASSERT_EQ(per_block.diagonal.size(), 2u);
  const Eigen::MatrixXd a = systems::LinearOperator::from_spec(per_block).dense();
  ASSERT_EQ(a.rows(), 20);
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(a(i, i), 1.0);
    EXPECT_EQ(a(10 + i, 10 + i), -0.2);
    EXPECT_EQ(a(i, (i + 1) % 10), 0.3);        // circulant within the block
    EXPECT_EQ(a(10 + i, 10 + (i + 3) % 10), 0.1);
    EXPECT_EQ(a(i, 10 + i), 0.0);              // no coupling between blocks
  }
  // Every row of a block sums to its diagonal plus the bands: 1.6 and 0.4.
  EXPECT_NEAR(a.row(3).sum(), 1.6, 1e-12);
  EXPECT_NEAR(a.row(13).sum(), 0.4, 1e-12);

  const auto shared = io::load_config(path, {"system.drift.A.banded.diagonal=0.5"}).system.drift.A;
  ASSERT_EQ(shared.diagonal, (std::vector<double>{0.5, 0.5}));
  const Eigen::MatrixXd b = systems::LinearOperator::from_spec(shared).dense();
  EXPECT_EQ(b(0, 0), 0.5);
  EXPECT_EQ(b(19, 19), 0.5);

  auto wrong = per_block;
  wrong.diagonal = {0.5};
  EXPECT_THROW(systems::LinearOperator::from_spec(wrong), std::invalid_argument);
}

}  // namespace
}  // namespace pirl
