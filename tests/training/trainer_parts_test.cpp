// The trainer's parts alone: the data weights, the data term, the
// collocation sets and their schedule, the learning rate, the shards and the
// history's checkpoint form.
#include <cmath>
#include <set>

#include <gtest/gtest.h>

#include "training/checkpoint.hpp"
#include "training/collocation.hpp"
#include "training/loss.hpp"
#include "training/trainer.hpp"
#include "training/tiny_problem.hpp"

namespace pirl {
namespace {

using namespace test::tiny;
using training::DataLossKind;

const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);

TEST(TrainerData, SqrtWeightsAreScaledByTheMedianRelativeVariance) {
  // s²/ȳ² = 1/(w ȳ²): 0.25, 1, 4 -> κ = 1 (the median), so √(wκ) = √w.
  const std::vector<double> y = {2.0, 1.0, 0.5}, w = {1.0, 1.0, 1.0};
  auto sw = training::scaled_sqrt_weights(w, y, false);
  ASSERT_EQ(sw.size(), 3u);
  EXPECT_DOUBLE_EQ(sw[0], std::sqrt(1.0));
  // Doubling every weight leaves √(wκ) unchanged: κ halves.
  auto sw2 = training::scaled_sqrt_weights({2.0, 2.0, 2.0}, y, false);
  for (size_t i = 0; i < 3; ++i) EXPECT_DOUBLE_EQ(sw2[i], sw[i]);
  // V space: κ = median s² = median 1/w.
  auto sv = training::scaled_sqrt_weights({4.0, 1.0, 0.25}, y, true);
  EXPECT_DOUBLE_EQ(sv[0], 2.0);
  EXPECT_DOUBLE_EQ(sv[1], 1.0);
  EXPECT_DOUBLE_EQ(sv[2], 0.5);
}

TEST(TrainerData, RowsOfTheSelectionInPhiAndVSpace) {
  auto d = domain();
  auto ds = data(d);
  auto sel = training::select_training_rows(d, ds, options());
  ASSERT_FALSE(sel.rows.empty());
  auto rows = training::data_rows(ds, sel, 1, false);
  ASSERT_EQ(rows.y.size(), sel.rows.size());
  for (size_t i = 0; i < sel.rows.size(); ++i) {
    const auto& r = ds.rows[sel.rows[i]];
    EXPECT_EQ(rows.X(int64_t(i), 0), r.xi[0]);
    EXPECT_EQ(rows.t[i], r.t);
    EXPECT_EQ(rows.y[i], r.value);
    const double floor = 1e-3 * std::abs(r.value);  // SE = 0: the relative floor alone
    EXPECT_DOUBLE_EQ(rows.w[i], 1.0 / (floor * floor + 1e-300));
  }
}

TEST(TrainerData, ShardsPartitionTheRows) {
  for (int64_t n : {0, 1, 7, 600})
    for (int64_t world : {1, 2, 3, 4}) {
      int64_t next = 0;
      for (int64_t r = 0; r < world; ++r) {
        auto s = training::shard_of(n, r, world);
        EXPECT_EQ(s.lo, next);
        next += s.n;
      }
      EXPECT_EQ(next, n);
    }
}

TEST(TrainerLoss, DataTermsOnAKnownCase) {
  training::DataTensors d;
  d.y = torch::tensor({1.0, 2.0, 4.0}, f64).view({-1, 1});
  d.inv_y = 1.0 / d.y;
  d.sw = torch::tensor({1.0, 0.5, 2.0}, f64).view({-1, 1});
  const auto u = torch::tensor({2.0, 2.0, 3.0}, f64).view({-1, 1});  // errors 1, 0, -1
  EXPECT_DOUBLE_EQ(training::data_term(DataLossKind::mse, u, d).item<double>(), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(training::data_term(DataLossKind::relative, u, d).item<double>(), (1.0 + 0.0 + 1.0 / 16) / 3.0);
  EXPECT_DOUBLE_EQ(training::data_term(DataLossKind::weighted, u, d).item<double>(), (1.0 + 0.0 + 4.0) / 3.0);
  // A rank's share of a full-batch mean over 6 rows: the sum over 6.
  EXPECT_DOUBLE_EQ(training::data_term(DataLossKind::mse, u, d, 6.0).item<double>(), 2.0 / 6.0);
  EXPECT_EQ(training::data_loss_kind(training::DataLoss::log_weighted), DataLossKind::weighted);
  EXPECT_EQ(training::data_loss_kind(training::DataLoss::relative), DataLossKind::relative);
  EXPECT_EQ(training::data_loss_kind(training::DataLoss::mse), DataLossKind::mse);
}

TEST(TrainerCollocation, PointsArePureFunctionsOfSeedAndEpochInsideTheBox) {
  auto d = domain();
  auto o = options();
  Eigen::MatrixXd X, X2, X3;
  Eigen::VectorXd T, T2, T3;
  training::collocation_points(d, o, 11, 0, X, T);
  training::collocation_points(d, o, 11, 0, X2, T2);
  training::collocation_points(d, o, 11, 1, X3, T3);
  ASSERT_EQ(X.rows(), o.collocation);
  EXPECT_EQ(X, X2);
  EXPECT_EQ(T, T2);
  EXPECT_NE(X, X3);  // a fresh set per epoch
  for (int64_t i = 0; i < X.rows(); ++i) {
    EXPECT_GE(X(i, 0), 0.5);
    EXPECT_LE(X(i, 0), 1.5);
    EXPECT_GE(T(i), 0.0);
    EXPECT_LE(T(i), 1.0);
  }
  // Halton in time (a shifted van der Corput set in base 3): its 64 points
  // leave none of the 8 eighths of [0, 1] empty.
  std::set<int> bins;
  for (int64_t i = 0; i < T.size(); ++i) bins.insert(int(T(i) * 8));
  EXPECT_EQ(bins.size(), 8u);
  EXPECT_EQ(training::collocation_epoch(o, 6), 0);
  EXPECT_EQ(training::collocation_epoch(o, 7), 1);  // resample_every 7
}

TEST(TrainerCollocation, ScheduleAppendsTheDataPointsAsAnchors) {
  auto d = domain();
  auto ds = data(d);
  auto o = options();
  auto sel = training::select_training_rows(d, ds, o);
  auto rows = training::data_rows(ds, sel, 1, false);
  auto sw = training::scaled_sqrt_weights(rows.w, rows.y, false);
  auto tensors = training::data_tensors(rows, sw, f64, {0, int64_t(rows.y.size())}, false);
  pde::FeaturePde pde(d.model);
  training::CollocationSchedule s(d, o, 11, pde, tensors, f64, {0, o.collocation}, false);
  const auto& p = s.at(0);
  EXPECT_EQ(p.collocation, o.collocation);
  EXPECT_EQ(p.X.size(0), o.collocation + int64_t(sel.rows.size()));
  EXPECT_TRUE(torch::equal(p.X.narrow(0, o.collocation, int64_t(sel.rows.size())), tensors.X));
  EXPECT_EQ(p.c.alpha.size(0), p.X.size(0));
  const auto first = p.X.clone();
  EXPECT_TRUE(torch::equal(s.at(0).X, first));  // the same epoch: not redrawn
  EXPECT_FALSE(torch::equal(s.at(1).X, first));
  o.anchors = false;
  training::CollocationSchedule bare(d, o, 11, pde, tensors, f64, {0, o.collocation}, false);
  EXPECT_EQ(bare.at(0).X.size(0), o.collocation);
}

TEST(TrainerLoop, LearningRateSchedulesRunFromLrToLrFinal) {
  auto o = options();
  o.adam_steps = 11;
  o.lr = 1e-2;
  o.lr_final = 1e-4;
  for (const char* s : {"exponential", "cosine"}) {
    o.lr_schedule = *parse_enum<training::LrSchedule>(s);
    EXPECT_DOUBLE_EQ(training::learning_rate(o, 0), 1e-2) << s;
    EXPECT_NEAR(training::learning_rate(o, 10), 1e-4, 1e-18) << s;
  }
  o.lr_schedule = training::LrSchedule::exponential;
  EXPECT_NEAR(training::learning_rate(o, 5), 1e-3, 1e-15);  // geometric midpoint
  o.lr_schedule = training::LrSchedule::cosine;
  EXPECT_NEAR(training::learning_rate(o, 5), 0.5 * (1e-2 + 1e-4), 1e-15);
  o.lr_schedule = training::LrSchedule::constant;
  EXPECT_EQ(training::learning_rate(o, 7), 1e-2);
}

TEST(TrainerCheckpoint, HistoryRoundTripsThroughItsTensor) {
  std::vector<training::HistoryRow> h = {{0, 0, 1e-3, 2.5, 1.5, 1.0, 0.01}, {40, 1, 1.0, 0.25, 0.125, 0.125, 0.5}};
  auto back = training::history_from(training::history_tensor(h));
  ASSERT_EQ(back.size(), h.size());
  for (size_t i = 0; i < h.size(); ++i) {
    EXPECT_EQ(back[i].step, h[i].step);
    EXPECT_EQ(back[i].phase, h[i].phase);
    EXPECT_EQ(back[i].lr, h[i].lr);
    EXPECT_EQ(back[i].loss, h[i].loss);
    EXPECT_EQ(back[i].pde, h[i].pde);
    EXPECT_EQ(back[i].data, h[i].data);
    EXPECT_EQ(back[i].wall_s, h[i].wall_s);
  }
}

}  // namespace
}  // namespace pirl
