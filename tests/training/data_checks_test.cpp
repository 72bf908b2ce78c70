// The dataset diagnostics (training/data_checks.hpp), each check against
// data built to pass it and data built to fail it, on the one-feature LQ
// problem with a closed-form solution.
#include <cmath>
#include <sstream>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "tiny_problem.hpp"
#include "training/data_checks.hpp"

namespace pirl {
namespace {

using training::DataCheckReport;

int count(const DataCheckReport& r, const std::string& check) {
  int n = 0;
  for (const auto& f : r.findings) n += f.check == check;
  return n;
}

const training::DataFinding* find(const DataCheckReport& r, const std::string& check) {
  for (const auto& f : r.findings)
    if (f.check == check) return &f;
  return nullptr;
}

// Monte Carlo-like rows: the exact φ with a stated standard error and path count.
sampling::Dataset mc_data(const training::Domain& d, double se) {
  auto ds = test::tiny::data(d);
  for (auto& r : ds.rows) {
    r.n_paths = 1000;
    r.stderr_value = r.horizon > 0 ? se : 0.0;
    r.log_value = std::log(r.value);
    r.stderr_log = r.stderr_value / r.value;
  }
  return ds;
}

TEST(DataChecks, ExactAndMonteCarloDataOfTheConfigHaveNoFindings) {
  const auto d = test::tiny::domain();
  for (const auto& ds : {test::tiny::data(d), mc_data(d, 1e-3)}) {
    const auto r = training::check_data(d, ds);
    EXPECT_TRUE(r.ok()) << (r.findings.empty() ? "" : training::describe(r.findings.front()));
    EXPECT_EQ(r.rows, int64_t(ds.rows.size()));
    EXPECT_EQ(r.coverage.grid_points, int64_t(d.xi_axes[0].size() * d.t_axis.size()));
    EXPECT_EQ(r.coverage.covered, r.coverage.grid_points);
    EXPECT_EQ(r.coverage.off_grid_rows, 0);
  }
  // The stderr check applies only where there are Monte Carlo rows.
  const auto exact = training::check_data(d, test::tiny::data(d));
  EXPECT_EQ(exact.checks, (std::vector<std::string>{"terminal", "range", "coverage"}));
  const auto mc = training::check_data(d, mc_data(d, 1e-3));
  EXPECT_EQ(mc.checks, (std::vector<std::string>{"terminal", "range", "stderr", "coverage"}));
}

TEST(DataChecks, TerminalRowsOfAnotherCostAreFoundWithinFourStandardErrors) {
  const auto d = test::tiny::domain();  // r_T = 0.5 ξ²
  auto ds = mc_data(d, 1e-3);
  int terminal = 0;
  for (auto& r : ds.rows)
    if (r.horizon == 0) {
      r.value = std::exp(-2.0 * r.xi[0] * r.xi[0]);  // data made for r_T = 2 ξ²
      r.log_value = std::log(r.value);
      ++terminal;
    }
  auto rep = training::check_data(d, ds);
  ASSERT_EQ(count(rep, "terminal"), 1);
  EXPECT_EQ(find(rep, "terminal")->rows, terminal);
  EXPECT_NE(find(rep, "terminal")->message.find("another terminal cost"), std::string::npos);
  EXPECT_EQ(find(rep, "terminal")->first, "dataset row " + std::to_string(ds.rows.size() - size_t(terminal)));

  // A terminal row that carries a standard error may stray by up to 4 of them.
  ds = mc_data(d, 1e-3);
  for (auto& r : ds.rows)
    if (r.horizon == 0) {
      r.stderr_value = 1e-3;
      r.value += 3.9e-3;
    }
  EXPECT_EQ(count(training::check_data(d, ds), "terminal"), 0);
  for (auto& r : ds.rows)
    if (r.horizon == 0) r.value += 0.2e-3;  // 4.1 standard errors
  EXPECT_EQ(count(training::check_data(d, ds), "terminal"), 1);
}

TEST(DataChecks, TerminalRowsCompareVWhereBothPhiUnderflow) {
  auto d = test::tiny::domain();
  systems::CostSpec c = d.model.cost.spec();
  c.terminal_weights = Eigen::VectorXd::Constant(1, 1000.0);  // φ(ξ, T) = exp(−1000 ξ²) < 1e-250 for ξ ≥ 0.75
  d.model.cost = systems::FeatureCost(c);
  sampling::Dataset ds;
  ds.k = 1;
  sampling::DataRow r;
  r.xi = {1.0};
  r.t = 1.0;
  r.value = 0.0;  // underflowed
  r.log_value = -1000.0;
  ds.rows = {r};
  EXPECT_EQ(count(training::check_data(d, ds), "terminal"), 0);
  ds.rows[0].log_value = -1200.0;  // another cost, also underflowed in φ
  EXPECT_EQ(count(training::check_data(d, ds), "terminal"), 1);
}

TEST(DataChecks, PhiAboveOneIsFoundOnlyWhereTheCostsAreNonNegative) {
  auto d = test::tiny::domain();
  auto ds = mc_data(d, 1e-2);
  ds.rows[3].value = 1.5;
  auto rep = training::check_data(d, ds);
  ASSERT_EQ(count(rep, "range"), 1);
  EXPECT_EQ(find(rep, "range")->rows, 1);
  EXPECT_EQ(find(rep, "range")->first, "dataset row 3");
  // Within 4 standard errors of 1 is noise, not a finding.
  ds.rows[3].value = 1.0 + 3.9e-2;
  EXPECT_EQ(count(training::check_data(d, ds), "range"), 0);
  // With a negative running cost, φ > 1 is possible: not a finding.
  auto neg = test::tiny::domain(-0.5);
  ds = mc_data(neg, 1e-2);
  ds.rows[3].value = 1.5;
  EXPECT_EQ(count(training::check_data(neg, ds), "range"), 0);
  // φ < 0 is impossible whatever the cost.
  ds.rows[3].value = -0.1;
  EXPECT_EQ(count(training::check_data(neg, ds), "range"), 1);
}

TEST(DataChecks, ZeroStandardErrorsOfMonteCarloRowsAreFound) {
  const auto d = test::tiny::domain();
  auto ds = mc_data(d, 0.0);
  int64_t interior = 0;
  for (const auto& r : ds.rows) interior += r.horizon > 0;
  auto rep = training::check_data(d, ds);
  ASSERT_EQ(count(rep, "stderr"), 1);
  EXPECT_EQ(find(rep, "stderr")->rows, interior);
  // One zero among honest rows is still found; exact rows (n_paths 0) are not Monte Carlo.
  ds = mc_data(d, 1e-3);
  ds.rows[2].stderr_value = 0.0;
  EXPECT_EQ(find(training::check_data(d, ds), "stderr")->rows, 1);
  ds.rows[2].n_paths = 0;
  EXPECT_EQ(count(training::check_data(d, ds), "stderr"), 0);
}

TEST(DataChecks, MissingSlicesAndPointsOfTheGridAreFound) {
  const auto d = test::tiny::domain();  // ξ ∈ {0.5, ..., 1.5} (5), t ∈ {0, ..., 1} (5)
  auto ds = test::tiny::data(d);
  std::vector<sampling::DataRow> kept;
  for (const auto& r : ds.rows)
    if (r.t != 0.0 && !(r.t == 0.5 && r.xi[0] == 1.0)) kept.push_back(r);
  ds.rows = kept;
  auto rep = training::check_data(d, ds);
  ASSERT_EQ(count(rep, "coverage"), 2);
  EXPECT_NE(rep.findings[0].message.find("no row at t = 0 (1 of 5 grid times)"), std::string::npos)
      << rep.findings[0].message;
  EXPECT_EQ(rep.findings[1].rows, 1);
  EXPECT_NE(rep.findings[1].message.find("1 of the 20 grid points"), std::string::npos) << rep.findings[1].message;
  EXPECT_EQ(rep.findings[1].first, "xi = (1), t = 0.5");
  EXPECT_EQ(rep.coverage.times_with_rows, 4);
  EXPECT_EQ(rep.coverage.covered, 19);
  // Rows off the grid are counted, not found wanting.
  sampling::DataRow off = ds.rows.front();
  off.xi = {0.6};
  ds.rows.push_back(off);
  rep = training::check_data(d, ds);
  EXPECT_EQ(rep.coverage.off_grid_rows, 1);
  EXPECT_EQ(count(rep, "coverage"), 2);
}

training::Domain safety_domain() {
  auto d = test::tiny::domain();
  d.model.problem = reduction::ProblemKind::safety;
  systems::CostSpec c;  // safe set {ξ < 1.2}: r(ξ) = 1.2 − ξ
  c.kind = systems::CostSpec::Kind::min_affine;
  c.C = Eigen::MatrixXd::Constant(1, 1, -1.0);
  c.d = Eigen::VectorXd::Constant(1, 1.2);
  d.model.cost = systems::FeatureCost(c);
  return d;
}

TEST(DataChecks, SafetyRowsAtHorizonZeroAndOutsideTheSafeSetFollowTheBarrier) {
  const auto d = safety_domain();
  sampling::Dataset ds;
  ds.k = 1;
  ds.problem = reduction::ProblemKind::safety;
  for (double t : d.t_axis)
    for (double x : d.xi_axes[0]) {
      sampling::DataRow r;
      r.xi = {x};
      r.t = r.horizon = t;
      r.n_paths = 100;
      const bool safe = x < 1.2;
      r.value = !safe ? 0.0 : t == 0 ? 1.0 : 0.7;
      r.stderr_value = r.value == 0.0 || r.value == 1.0 ? 0.0 : 0.05;
      ds.rows.push_back(r);
    }
  auto rep = training::check_data(d, ds);
  EXPECT_TRUE(rep.ok()) << training::describe(rep.findings.front());
  ds.rows[1].value = 0.9;  // ξ = 0.75 at horizon 0: inside, F must be 1
  ds.rows[1].stderr_value = 0.01;
  ds.rows[8].value = 0.2;  // ξ = 1.25 at horizon 0.25: outside, F must be 0
  ds.rows[8].stderr_value = 0.01;
  rep = training::check_data(d, ds);
  ASSERT_EQ(count(rep, "terminal"), 1);
  EXPECT_EQ(find(rep, "terminal")->rows, 2);
  EXPECT_NE(find(rep, "terminal")->message.find("another barrier"), std::string::npos);
  ds.rows[6].value = 1.2;  // no probability exceeds 1
  EXPECT_EQ(count(training::check_data(d, ds), "range"), 1);
}

TEST(DataChecks, FindingsWarnOrUnderStrictDataRefuseNamingTheFile) {
  const auto d = test::tiny::domain();
  auto ds = mc_data(d, 0.0);
  ds.source = "foreign.csv";
  const auto rep = training::check_data(d, ds);
  ASSERT_FALSE(rep.ok());
  std::ostringstream log;
  RunContext ctx = test::tiny::ctx();
  ctx.log = &log;
  training::enforce_data_checks(rep, false, ctx, ds.source);
  EXPECT_NE(log.str().find("train: warning: data check stderr: "), std::string::npos) << log.str();
  try {
    training::enforce_data_checks(rep, true, ctx, ds.source);
    FAIL() << "strict data checks did not refuse";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("train.strict_data: foreign.csv fails 1 data check:"), std::string::npos) << m;
    EXPECT_NE(m.find("data check stderr:"), std::string::npos) << m;
  }
}

TEST(DataChecks, TheTrainerRecordsItsChecksAndRefusesUnderStrictData) {
  const auto d = test::tiny::domain();
  auto ds = mc_data(d, 0.0);
  auto o = test::tiny::options();
  o.adam_steps = 5;
  o.lbfgs_steps = 0;
  std::ostringstream log;
  RunContext ctx = test::tiny::ctx();
  ctx.log = &log;
  auto res = training::train(d, ds, o, ctx);
  EXPECT_EQ(count(res.summary.data_checks, "stderr"), 1);
  EXPECT_EQ(res.summary.steps_done, 5);
  EXPECT_NE(log.str().find("train: warning: data check stderr"), std::string::npos);
  o.strict_data = true;
  EXPECT_THROW(training::train(d, ds, o, ctx), InputError);
  EXPECT_TRUE(training::train(d, mc_data(d, 1e-3), o, ctx).summary.data_checks.ok());
}

}  // namespace
}  // namespace pirl
