// Accuracy benchmarks of the well-posed protocol (issue 4 targets), on data
// with Monte Carlo-sized noise: each value gets Gaussian noise with the exact
// standard error of a 1000-path estimator (Var exp(−S) = E exp(−2S) − φ², in
// closed form for LQ; F(1 − F)/n for safety). References are exact: the
// scalar Riccati solution, and Crank–Nicolson survival for safety (F = F₁F₂).
// Also the paper's protocol, reported next to it. Label: slow.
#include <cstdio>

#include <gtest/gtest.h>

#include "core/rng.hpp"
#include "io/config.hpp"
#include "io/problem.hpp"
#include "pde/lq_closed_form.hpp"
#include "support/test_support.hpp"
#include "training/train.hpp"

namespace pirl {
namespace {

constexpr int64_t kPaths = 1000;

struct Setup {
  io::ExperimentConfig cfg;
  training::Domain dom;
};

Setup setup(const std::string& config, const std::vector<std::string>& sets = {}) {
  Setup s;
  s.cfg = io::load_config(test::source_path(config), sets);
  RunContext ctx;
  ctx.seed = 1;
  ctx.progress = false;
  auto problem = io::build_problem(s.cfg, ctx);
  s.dom.model = problem.model();
  s.dom.T = s.cfg.problem.T;
  s.dom.xi_axes = s.cfg.grid.xi;
  s.dom.t_axis = s.cfg.grid.t;
  s.dom.test_t = s.cfg.evaluate.test_t;
  return s;
}

std::vector<test::ScalarLq> lq_of(const training::Domain& d) {
  std::vector<test::ScalarLq> f;
  const auto& w = d.model.cost.spec().weights;
  for (int i = 0; i < d.k(); ++i)
    f.push_back({d.model.features[size_t(i)].drift.slope, d.model.features[size_t(i)].alpha.value, w(i), w(i)});
  return f;
}

sampling::Dataset noisy(const training::Domain& d, const std::function<double(const std::vector<double>&, double)>& mean,
                        const std::function<double(const std::vector<double>&, double, double)>& se, uint64_t seed) {
  sampling::Dataset ds;
  ds.k = d.k();
  ds.problem = d.model.problem;
  RandomStream rs(seed, 99);
  for (double t : d.t_axis)
    for (double x1 : d.xi_axes[0])
      for (double x2 : d.xi_axes[1]) {
        sampling::DataRow r;
        r.xi = {x1, x2};
        r.t = t;
        double m = mean(r.xi, t);
        r.stderr_value = se(r.xi, t, m);
        r.value = m + r.stderr_value * rs.normal();
        if (d.model.problem == reduction::ProblemKind::value) r.value = std::max(r.value, 1e-3 * m);
        r.n_paths = kPaths;
        ds.rows.push_back(r);
      }
  return ds;
}

void report(const char* name, const training::TrainResult& res, const training::EvalSummary& ev) {
  std::printf("[%s] %lld steps in %.1f s (%.0f steps/s), %lld data rows (%lld interior, %lld lateral)\n", name,
              (long long)res.summary.steps_done, res.summary.train_s, res.summary.steps_per_s,
              (long long)res.summary.n_data, (long long)res.summary.n_data_interior,
              (long long)res.summary.n_data_lateral);
  std::printf("[%s] test t=%.2f: abs %.5f  pct %.3f %%  V abs %.5f | unseen points: abs %.5f pct %.3f %%\n", name,
              ev.test.t, ev.test.abs_err, ev.test.pct_err, ev.test.v_abs_err, ev.test_unseen.abs_err,
              ev.test_unseen.pct_err);
  for (const auto& s : ev.slices) std::printf("    t=%.2f abs %.5f pct %.3f %%\n", s.t, s.abs_err, s.pct_err);
}

training::TrainOptions budget() {
  training::TrainOptions o;
  o.adam_steps = 3000;
  o.lr = 3e-3;
  o.lr_final = 1e-4;
  o.lbfgs_steps = 1000;
  o.checkpoint_every = 0;
  o.interior_t = {1.0, 1.5};
  return o;
}

RunContext ctx() {
  RunContext c;
  c.seed = 1;
  c.progress = false;
  return c;
}

void value_benchmark(const char* config, const char* name, const std::string& protocol, double target_pct) {
  auto s = setup(config);
  auto f = lq_of(s.dom);
  const double T = s.dom.T;
  auto phi = [&](const std::vector<double>& xi, double t) { return test::lq_phi(f, xi, t, T); };
  auto se = [&](const std::vector<double>& xi, double t, double m) {
    return std::sqrt(std::max(0.0, test::lq_phi_second_moment(f, xi, t, T) - m * m) / double(kPaths));
  };
  auto data = noisy(s.dom, phi, se, 17);
  auto o = budget();
  o.protocol = *parse_enum<training::Protocol>(protocol);
  auto res = training::train(s.dom, data, o, ctx());
  auto truth = [&](const Eigen::VectorXd& xi, double t) { return phi({xi(0), xi(1)}, t); };
  auto ev = training::evaluate(res.field, s.dom, truth, &res.selection, &data);
  report(name, res, ev);
  if (target_pct > 0) {
    EXPECT_LT(ev.test.pct_err, target_pct);
  }
}

TEST(Accuracy, Value3dCodeScalingWellPosed) { value_benchmark("experiments/value_3d_code.json", "value_3d_code", "well_posed", 1.0); }
// The paper text's costs, end to end through `pirl run` on real reduced MC
// data (experiments/value_3d.json: 10,000 paths per point, V-space data loss).
// φ at t = 0.5 is 1e-3..3e-2 and the path costs are heavy-tailed, so the
// Gaussian 1000-path noise model above does not describe this regime.
TEST(Accuracy, Value3dTextCostsPipeline) {
  auto dir = test::fresh_dir("acc_value_3d_text");
  auto r = test::run_pirl({"run", test::source_path("experiments/value_3d.json"), "--out", dir.string(), "-q",
                           "--threads", "2"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "metrics.json");
  std::printf("[value_3d pipeline] test pct %.3f %%, V abs %.4f, MC data pct %.3f %%\n",
              m["test"]["pct_err"].get<double>(), m["test"]["v_abs_err"].get<double>(),
              m["mc"]["test"]["pct_err"].get<double>());
  EXPECT_LT(m["test"]["pct_err"].get<double>(), 5.0);
  EXPECT_LT(m["test"]["pct_err"].get<double>(), m["mc"]["test"]["pct_err"].get<double>());
}
// The paper's protocol is reported, not asserted: it is ill-posed (NOTES.md).
TEST(Accuracy, Value3dCodeScalingPaperProtocol) { value_benchmark("experiments/value_3d_code.json", "value_3d_code/paper", "paper", -1); }

TEST(Accuracy, Safety3dWellPosed) {
  auto s = setup("experiments/safety_3d.json");
  std::vector<double> times = s.dom.t_axis;
  const auto& m = s.dom.model;
  auto F1 = test::survival_fd(m.features[0].drift.slope, m.features[0].alpha.value, 4.0, -8.0, 2001, 5e-4, times);
  auto F2 = test::survival_fd(m.features[1].drift.slope, m.features[1].alpha.value, 4.0, -8.0, 2001, 5e-4, times);
  auto ti = [&](double t) {
    size_t i = 0;
    while (i + 1 < times.size() && std::abs(times[i] - t) > 1e-9) ++i;
    return i;
  };
  auto F = [&](const std::vector<double>& xi, double t) { return F1.at(ti(t), xi[0]) * F2.at(ti(t), xi[1]); };
  auto se = [&](const std::vector<double>&, double, double p) { return std::sqrt(std::max(0.0, p * (1 - p)) / kPaths); };
  auto data = noisy(s.dom, F, se, 23);
  auto o = budget();
  o.interior_t = {0.0, 0.5};
  auto res = training::train(s.dom, data, o, ctx());
  auto truth = [&](const Eigen::VectorXd& xi, double t) { return F({xi(0), xi(1)}, t); };
  auto ev = training::evaluate(res.field, s.dom, truth, &res.selection, &data);
  report("safety_3d", res, ev);
  EXPECT_LT(ev.test.abs_err, 0.01);
}

}  // namespace
}  // namespace pirl
