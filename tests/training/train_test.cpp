// The trainer on a one-feature LQ problem with a closed-form solution:
// data selection, convergence within a fixed budget, exact resume, failure on
// a non-finite loss, and the metrics it reports.
#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>

#include "io/training_json.hpp"
#include "core/checkpoint.hpp"
#include "core/error.hpp"
#include "core/grid.hpp"
#include "pde/lq_closed_form.hpp"
#include "support/test_support.hpp"
#include "training/train.hpp"

namespace pirl {
namespace {

using reduction::Fit1D;

const test::ScalarLq kLq{1.0, 1.0, 0.5, 0.5};  // dξ = ξ dt + dB, r = ½ξ²
constexpr double kT = 1.0;

training::Domain tiny_domain() {
  training::Domain d;
  d.model.problem = reduction::ProblemKind::value;
  d.model.features = {{Fit1D::constant_fit(kLq.alpha), Fit1D::affine_fit(kLq.a, 0.0)}};
  systems::CostSpec c;
  c.kind = systems::CostSpec::Kind::quadratic;
  c.weights = Eigen::VectorXd::Constant(1, kLq.r2);
  d.model.cost = systems::FeatureCost(c);
  d.T = kT;
  d.xi_axes = {make_axis(0.5, 1.5, 0.125)};
  d.t_axis = make_axis(0.0, 1.0, 0.125);
  d.test_t = {0.25};
  return d;
}

double truth(const Eigen::VectorXd& xi, double t) { return test::lq_phi({kLq}, {xi(0)}, t, kT); }

sampling::Dataset exact_data(const training::Domain& d) {
  sampling::Dataset ds;
  ds.k = 1;
  ds.problem = reduction::ProblemKind::value;
  for (double t : d.t_axis)
    for (double x : d.xi_axes[0]) {
      sampling::DataRow r;
      r.xi = {x};
      r.t = t;
      r.horizon = kT - t;
      r.value = test::lq_phi({kLq}, {x}, t, kT);
      ds.rows.push_back(r);
    }
  return ds;
}

training::TrainOptions tiny_options() {
  training::TrainOptions o;
  o.hidden = {16, 16};
  o.interior_t = {0.5, 1.0};
  o.collocation = 200;
  o.adam_steps = 400;
  o.lr = 5e-3;
  o.lr_final = 5e-4;
  o.lbfgs_steps = 100;
  o.checkpoint_every = 0;
  return o;
}

RunContext quiet_ctx(uint64_t seed = 5) {
  RunContext ctx;
  ctx.seed = seed;
  ctx.progress = false;
  return ctx;
}

TEST(DataSelection, WellPosedAddsLateralFacesForAllTimes) {
  auto d = tiny_domain();
  auto ds = exact_data(d);
  auto o = tiny_options();
  auto wp = training::select_training_rows(d, ds, o);
  // 9 times x 2 faces; interior: t in {0.5, ..., 1.0} (5 times) x 7 inner points.
  EXPECT_EQ(wp.lateral, 18);
  EXPECT_EQ(wp.interior, 35);
  o.protocol = training::Protocol::paper;
  auto pp = training::select_training_rows(d, ds, o);
  EXPECT_EQ(pp.lateral, 0);
  EXPECT_EQ(pp.interior, 45);
  o.interior_t = {0.0, 1.0};  // the test slice t = 0.25 stays out
  auto ex = training::select_training_rows(d, ds, o);
  EXPECT_EQ(ex.interior, 8 * 9);
}

// A tiny well-posed problem trains below 0.5 % test error (t = 0.25, which
// has no interior data) within 400 Adam + 100 L-BFGS steps.
TEST(Train, TinyProblemReachesStatedError) {
  auto d = tiny_domain();
  auto ds = exact_data(d);
  auto res = training::train(d, ds, tiny_options(), quiet_ctx());
  auto ev = training::evaluate(res.field, d, truth, &res.selection, &ds);
  EXPECT_EQ(res.summary.termination, training::Termination::completed);
  EXPECT_EQ(res.summary.steps_done, 500);
  EXPECT_LT(ev.test.pct_err, 0.5) << "abs " << ev.test.abs_err;
  EXPECT_LT(ev.test_unseen.pct_err, 0.5);
  EXPECT_GT(ev.test_unseen.points, 0);
  EXPECT_LT(ev.test.v_abs_err, 0.005);
  auto m = io::train_metrics_json(res.summary, ev);
  EXPECT_DOUBLE_EQ(m["test"]["pct_err"].get<double>(), ev.test.pct_err);
  EXPECT_TRUE(m.contains("train_s"));
  EXPECT_TRUE(m.contains("steps_per_s"));
  EXPECT_TRUE(m["test"].contains("v_abs_err"));
}

// Large costs: φ reaches 1e-25 (r2 = 25) and 1e-49 (r2 = 50, below float32).
// Inverse-variance weights 1/SE² ~ 1e55 overflow float32, so the weighted
// loss must carry √w; below float32's range it is refused with a message that
// names the way out; the V-space loss runs there, and fits V = −log φ to 1 %
// of its size where the tiny budget resolves V (r2 = 2).
sampling::Dataset lq_rows(const training::Domain& d, const test::ScalarLq& lq, double* smallest) {
  sampling::Dataset ds;
  ds.k = 1;
  ds.problem = reduction::ProblemKind::value;
  *smallest = 1;
  for (double t : d.t_axis)
    for (double x : d.xi_axes[0]) {
      sampling::DataRow r;
      r.xi = {x};
      r.t = t;
      r.horizon = kT - t;
      r.log_value = std::log(test::lq_phi({lq}, {x}, t, kT));
      r.value = std::exp(r.log_value);
      const bool terminal = t == kT;
      r.stderr_value = terminal ? 0.0 : 0.2 * r.value;  // MC-like: 20 % relative
      r.stderr_log = terminal ? 0.0 : 0.2;
      *smallest = std::min(*smallest, r.value);
      ds.rows.push_back(r);
    }
  return ds;
}

training::Domain with_cost(training::Domain d, double r2) {
  systems::CostSpec c;
  c.kind = systems::CostSpec::Kind::quadratic;
  c.weights = Eigen::VectorXd::Constant(1, r2);
  d.model.cost = systems::FeatureCost(c);
  return d;
}

TEST(Train, WeightedLossesHandleUnderflowScaleValues) {
  double smallest = 1;
  {
    const test::ScalarLq lq{1.0, 1.0, 25.0, 25.0};
    auto d = with_cost(tiny_domain(), lq.r2);
    auto ds = lq_rows(d, lq, &smallest);
    ASSERT_LT(smallest, 1e-24);
    auto o = tiny_options();
    o.data_loss = training::DataLoss::weighted;
    o.adam_steps = 50;
    o.lbfgs_steps = 0;
    auto res = training::train(d, ds, o, quiet_ctx());
    EXPECT_EQ(res.summary.termination, training::Termination::completed);
    EXPECT_TRUE(std::isfinite(res.summary.final_loss));
    o.data_loss = training::DataLoss::log_weighted;
    res = training::train(d, ds, o, quiet_ctx());
    EXPECT_TRUE(std::isfinite(res.summary.final_loss));
  }
  {
    // Accuracy of the V-space fit where the tiny budget can resolve V.
    const test::ScalarLq lq{1.0, 1.0, 2.0, 2.0};
    auto d = with_cost(tiny_domain(), lq.r2);
    auto ds = lq_rows(d, lq, &smallest);
    auto o = tiny_options();
    o.data_loss = training::DataLoss::log_weighted;
    auto res = training::train(d, ds, o, quiet_ctx());
    auto truth_lq = [&](const Eigen::VectorXd& xi, double t) { return test::lq_phi({lq}, {xi(0)}, t, kT); };
    auto ev = training::evaluate(res.field, d, truth_lq, &res.selection, &ds);
    const double V = -std::log(truth_lq(Eigen::VectorXd::Constant(1, 1.0), d.test_t[0]));
    EXPECT_LT(ev.test.v_abs_err, 0.01 * V) << "V(1, 0.25) = " << V;
  }
  const test::ScalarLq lq{1.0, 1.0, 50.0, 50.0};
  auto d = with_cost(tiny_domain(), lq.r2);
  auto ds = lq_rows(d, lq, &smallest);
  ASSERT_LT(smallest, 1e-45);
  auto o = tiny_options();
  o.data_loss = training::DataLoss::weighted;
  try {
    training::train(d, ds, o, quiet_ctx());
    ADD_FAILURE() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("use train.data_loss = log_weighted"), std::string::npos) << e.what();
  }
  o.data_loss = training::DataLoss::log_weighted;
  o.adam_steps = 20;
  o.lbfgs_steps = 0;
  EXPECT_EQ(training::train(d, ds, o, quiet_ctx()).summary.termination, training::Termination::completed);
  o.output = models::OutputTransform::identity;
  EXPECT_THROW(training::train(d, ds, o, quiet_ctx()), InputError);
}

void expect_same_parameters(training::TrainResult& a, training::TrainResult& b) {
  auto pa = a.field->parameters(), pb = b.field->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;
}

// Stop at step K (as if killed after a checkpoint), resume, and end with
// bit-identical parameters: once inside Adam, once inside L-BFGS.
TEST(Train, ResumeIsBitIdentical) {
  auto d = tiny_domain();
  auto ds = exact_data(d);
  auto o = tiny_options();
  o.adam_steps = 30;
  o.lbfgs_steps = 20;
  o.lbfgs_chunk = 5;
  o.checkpoint_every = 10;
  o.resample_every = 7;  // collocation sets must be redrawn identically too
  auto full = training::train(d, ds, o, quiet_ctx(), {test::fresh_dir("full")});
  for (int64_t stop : {20, 40}) {
    auto dir = test::fresh_dir("stop" + std::to_string(stop));
    auto part = training::train(d, ds, o, quiet_ctx(), {dir, false, stop});
    EXPECT_EQ(part.summary.termination, training::Termination::stopped);
    EXPECT_EQ(part.summary.steps_done, stop);
    auto rest = training::train(d, ds, o, quiet_ctx(), {dir, true, -1});
    EXPECT_EQ(rest.summary.resumed_from, stop);
    EXPECT_EQ(rest.summary.steps_done, 50);
    expect_same_parameters(full, rest);
    EXPECT_EQ(rest.summary.history.size(), full.summary.history.size());
    EXPECT_TRUE(std::filesystem::exists(dir / "loss_history.csv"));
  }
  // A different seed gives a different network.
  auto other = training::train(d, ds, o, quiet_ctx(6));
  EXPECT_FALSE(torch::equal(other.field->parameters()[0], full.field->parameters()[0]));
}

TEST(Train, ResumeWithoutCheckpointIsAnInputError) {
  auto d = tiny_domain();
  auto ds = exact_data(d);
  EXPECT_THROW(training::train(d, ds, tiny_options(), quiet_ctx(), {test::fresh_dir("none"), true, -1}),
               InputError);
}

// A diverging run (absurd learning rate, float32 overflow) stops with a
// RuntimeFailure and leaves its last checkpoint loadable.
TEST(Train, NonFiniteLossFailsAndKeepsCheckpoint) {
  auto d = tiny_domain();
  auto ds = exact_data(d);
  auto o = tiny_options();
  o.output = models::OutputTransform::identity;
  o.residual = pde::ResidualScale::plain;
  o.data_loss = training::DataLoss::mse;
  o.lr = 1e30;
  o.lr_schedule = training::LrSchedule::constant;
  o.checkpoint_every = 1;
  auto dir = test::fresh_dir("nan");
  EXPECT_THROW(training::train(d, ds, o, quiet_ctx(), {dir}), RuntimeFailure);
  ASSERT_TRUE(std::filesystem::exists(dir / "checkpoint.pt"));
  std::string why;
  auto record = read_checkpoint(dir / "checkpoint.pt", &why);
  ASSERT_TRUE(record) << why;
  EXPECT_EQ(record->format.kind, "train");
  const std::string& payload = record->payload;
  torch::serialize::InputArchive a;
  a.load_from(payload.data(), payload.size());
  torch::Tensor st;
  a.read("step", st);
  EXPECT_GE(st.item<int64_t>(), 1);
}

}  // namespace
}  // namespace pirl
