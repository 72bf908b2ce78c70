#include "control/closed_loop.hpp"

#include <atomic>
#include <cmath>
#include <mutex>
#include <sstream>

#include "control/dynamics.hpp"
#include "core/communicator.hpp"
#include "core/error.hpp"
#include "core/parallel_for.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "sampling/normals.hpp"

namespace pirl::control {

namespace {

using streams::kClosedLoopTag;

int64_t whole_steps(double span, double dt, const std::string& where) {
  if (!(dt > 0) || !std::isfinite(dt)) throw_input(where, "expected a positive step, got " + std::to_string(dt));
  const double q = span / dt;
  const double qr = std::round(q);
  if (qr < 1 || std::abs(q - qr) > 1e-6 * std::max(1.0, q)) {
    std::ostringstream s;
    s << "dt = " << dt << " does not divide the horizon " << span;
    throw_input(where, s.str());
  }
  if (qr > 1e8) throw_input(where, "more than 1e8 steps");
  return int64_t(qr);
}

}  // namespace

namespace {

// The number of Euler steps; InputError for inconsistent inputs.
int64_t check_inputs(const systems::Sde& sde, const systems::FeatureMap& features, const std::vector<Eigen::VectorXd>& x0,
                     const ClosedLoopOptions& opt) {
  const int n = sde.dim();
  if (features.input_dim() != n)
    throw_input("features", "the features take " + std::to_string(features.input_dim()) +
                                "-dimensional states, the system has n = " + std::to_string(n));
  if (x0.empty()) throw_input("control.initial_states", "no initial states");
  for (size_t s = 0; s < x0.size(); ++s)
    if (x0[s].size() != n)
      throw_input("control.initial_states[" + std::to_string(s) + "]",
                  "expected " + std::to_string(n) + " entries (system.dim), got " + std::to_string(x0[s].size()));
  if (opt.rollouts < 2) throw_input("control.rollouts", "expected at least 2 rollouts (for a standard error)");
  if (opt.block < 1) throw_input("control.block", "expected at least 1 rollout per block");
  if (!(opt.T > opt.t0)) throw_input("control.horizon", "the simulated span must have positive length");
  const int64_t steps = whole_steps(opt.T - opt.t0, opt.dt, "control.dt");
  if ((opt.rollouts + opt.block - 1) / opt.block > 0xFFFF || x0.size() > 0xFFFF)
    throw_input("control.rollouts", "more than 65535 blocks per state or states; raise control.block");
  return steps;
}

// A distributed run's results of one controller, summed over the ranks:
// every rank holds zeros where the others' rollouts are, so the sums are
// exact and the costs those of one process, bit for bit. The feature range
// is the min / max over the ranks; the kept paths are rank 0's (block 0).
void merge_ranks(Communicator& comm, RolloutSet& set, double& outside) {
  for (auto& per_state : set.cost) comm.allreduce_sum(per_state.data(), per_state.size());
  comm.allreduce_sum(&outside, 1);
  comm.allreduce_sum(&set.control_s, 1);
  const Eigen::Index k = set.xi_min.size();
  std::vector<double> mm(size_t(2 * k));
  for (Eigen::Index i = 0; i < k; ++i) mm[size_t(i)] = set.xi_min[i], mm[size_t(k + i)] = set.xi_max[i];
  const std::vector<double> all = comm.allgather(mm.data(), mm.size());
  for (int r = 0; r < comm.size(); ++r)
    for (Eigen::Index i = 0; i < k; ++i) {
      set.xi_min[i] = std::min(set.xi_min[i], all[size_t(r * 2 * k + i)]);
      set.xi_max[i] = std::max(set.xi_max[i], all[size_t(r * 2 * k + k + i)]);
    }
}

}  // namespace

ClosedLoopResult simulate_closed_loop(const systems::Sde& sde, const systems::FeatureMap& features,
                                      const systems::FeatureCost& cost,
                                      const std::vector<const Controller*>& controllers,
                                      const std::vector<Eigen::VectorXd>& x0, const ClosedLoopOptions& opt,
                                      const RunContext& ctx) {
  Stopwatch clock;
  const int64_t steps = check_inputs(sde, features, x0, opt);
  const int64_t nb = (opt.rollouts + opt.block - 1) / opt.block;

  BatchDynamics dyn(sde, features, cost);
  const int m = dyn.m(), k = dyn.k();
  const size_t C = controllers.size();
  const int64_t S = int64_t(x0.size());
  ClosedLoopResult res;
  res.sets.resize(C);
  for (size_t c = 0; c < C; ++c) {
    res.sets[c].controller = controllers[c]->name();
    res.sets[c].cost.assign(size_t(S), std::vector<double>(size_t(opt.rollouts), 0.0));
  }
  const int64_t keep = std::min(opt.keep_paths, std::min(opt.rollouts, opt.block));
  std::vector<std::vector<double>> control_s(size_t(S * nb), std::vector<double>(C, 0.0));
  const int kb = opt.box_features ? opt.box_features->output_dim() : k;
  const bool box = opt.box_lo.size() == kb && opt.box_hi.size() == kb;
  // Per task and controller: feature minima, maxima and the count of states outside the box.
  std::vector<std::vector<Eigen::VectorXd>> lo(size_t(S * nb)), hi(size_t(S * nb));
  std::vector<std::vector<int64_t>> outside(size_t(S * nb), std::vector<int64_t>(C, 0));
  std::atomic<int64_t> done{0};
  std::mutex progress_mutex;
  // A distributed run: rank r simulates the blocks r, r + N, ... (each keeps
  // its Philox stream); the ranks then sum their disjoint results.
  const int64_t world = ctx.world_size(), rank = ctx.rank();
  int64_t my_rollouts = 0;
  for (int64_t task = rank; task < S * nb; task += world)
    my_rollouts += std::min(opt.block, opt.rollouts - (task % nb) * opt.block);
  Progress progress("closed loop", my_rollouts, "rollouts", *ctx.log, 1.0, ctx.progress);
  const double sqdt = std::sqrt(opt.dt);

  parallel_for(S * nb, ctx.threads, [&](int64_t task) {
    if (task % world != rank) return;
    const int64_t s = task / nb, b = task % nb;
    const int64_t r0 = b * opt.block, B = std::min(opt.block, opt.rollouts - r0);
    sampling::NormalStream rng(ctx.seed, control_stream(kClosedLoopTag, uint64_t(s), uint64_t(b), 0));
    std::vector<Eigen::MatrixXd> X(C, x0[size_t(s)].replicate(1, B));
    std::vector<Eigen::VectorXd> acc(C, Eigen::VectorXd::Zero(B)), c_prev(C);
    const bool keeping = s == 0 && b == 0 && keep > 0;
    std::vector<Eigen::MatrixXd> kept(keeping ? C * size_t(keep) : 0, Eigen::MatrixXd(k, steps + 1));
    lo[size_t(task)].assign(C, Eigen::VectorXd::Constant(k, INFINITY));
    hi[size_t(task)].assign(C, Eigen::VectorXd::Constant(k, -INFINITY));
    auto record = [&](size_t c, const Eigen::MatrixXd& XI, int64_t j) {
      auto& l = lo[size_t(task)][c];
      auto& h = hi[size_t(task)][c];
      l = l.cwiseMin(XI.rowwise().minCoeff());
      h = h.cwiseMax(XI.rowwise().maxCoeff());
      if (box && j > 0) {
        const Eigen::MatrixXd XB = opt.box_features ? feature_values(*opt.box_features, X[c]) : Eigen::MatrixXd();
        const Eigen::MatrixXd& P = opt.box_features ? XB : XI;
        for (Eigen::Index b = 0; b < P.cols(); ++b)
          outside[size_t(task)][c] +=
              ((P.col(b).array() < opt.box_lo.array()) || (P.col(b).array() > opt.box_hi.array())).any();
      }
      if (!keeping) return;
      for (int64_t p = 0; p < keep; ++p) kept[c * size_t(keep) + size_t(p)].col(j) = XI.col(p);
    };
    for (size_t c = 0; c < C; ++c) {
      Eigen::MatrixXd XI = dyn.features(X[c]);
      c_prev[c] = dyn.running(XI);
      record(c, XI, 0);
    }
    Eigen::MatrixXd dW(m, B);
    BatchDynamics::Workspace ws;
    std::vector<double>& ctl_s = control_s[size_t(task)];
    for (int64_t j = 0; j < steps; ++j) {
      const double t = opt.t0 + double(j) * opt.dt;
      rng.fill(dW.data(), size_t(m) * size_t(B));
      dW *= sqdt;
      for (size_t c = 0; c < C; ++c) {
        Stopwatch cs;
        Eigen::MatrixXd U = controllers[c]->control(X[c], t);
        ctl_s[c] += cs.seconds();
        if (U.rows() != m || U.cols() != B)
          throw RuntimeFailure("control: controller " + controllers[c]->name() + " returned " +
                               std::to_string(U.rows()) + "x" + std::to_string(U.cols()) + ", expected " +
                               std::to_string(m) + "x" + std::to_string(B));
        if (!U.allFinite())
          throw RuntimeFailure("control: controller " + controllers[c]->name() + " gave a non-finite control at t = " +
                               std::to_string(t));
        dyn.step(X[c], &U, dW, opt.dt, ws);
        Eigen::MatrixXd XI = dyn.features(X[c]);
        Eigen::VectorXd cn = dyn.running(XI);
        acc[c] += (0.5 * (c_prev[c] + cn) + 0.5 * U.colwise().squaredNorm().transpose()) * opt.dt;
        c_prev[c] = std::move(cn);
        record(c, XI, j + 1);
        if (j + 1 == steps) acc[c] += dyn.terminal(XI);
      }
    }
    for (size_t c = 0; c < C; ++c) {
      if (!acc[c].allFinite())
        throw RuntimeFailure("control: non-finite realised cost under " + controllers[c]->name() +
                             " (the state diverged; reduce control.dt)");
      auto& out = res.sets[c].cost[size_t(s)];
      for (int64_t i = 0; i < B; ++i) out[size_t(r0 + i)] = acc[c][i];
    }
    if (keeping)
      for (size_t c = 0; c < C; ++c)
        for (int64_t p = 0; p < keep; ++p) res.sets[c].paths.push_back(kept[c * size_t(keep) + size_t(p)]);
    const int64_t d = done += B;
    if (ctx.progress) {
      std::lock_guard<std::mutex> lock(progress_mutex);
      progress.update(d);
    }
  });
  if (ctx.progress) progress.finish();

  for (const auto& row : control_s)
    for (size_t c = 0; c < C; ++c) res.sets[c].control_s += row[c];
  for (size_t c = 0; c < C; ++c) {
    auto& set = res.sets[c];
    set.xi_min = Eigen::VectorXd::Constant(k, INFINITY);
    set.xi_max = Eigen::VectorXd::Constant(k, -INFINITY);
    double out = 0;
    for (size_t q = 0; q < lo.size(); ++q) {
      if (lo[q].empty()) continue;  // another rank's block
      set.xi_min = set.xi_min.cwiseMin(lo[q][c]);
      set.xi_max = set.xi_max.cwiseMax(hi[q][c]);
      out += double(outside[q][c]);
    }
    if (ctx.comm) merge_ranks(*ctx.comm, set, out);
    set.outside_fraction = out / double(S * opt.rollouts * steps);
  }
  auto& sum = res.summary;
  sum.states = S;
  sum.rollouts = opt.rollouts;
  sum.steps = steps;
  sum.blocks = S * nb;
  sum.dt = opt.dt;
  sum.t0 = opt.t0;
  sum.T = opt.T;
  sum.seed = ctx.seed;
  sum.threads = ctx.threads;
  sum.wall_s = clock.seconds();
  return res;
}

// ---------------------------------------------------------------- statistics

CostStats cost_stats(const std::vector<std::vector<double>>& cost) {
  CostStats st;
  const double S = double(cost.size());
  double var_mean = 0.0, pooled = 0.0;
  for (const auto& c : cost) {
    const double M = double(c.size());
    double mean = 0.0;
    for (double v : c) mean += v;
    mean /= M;
    double ss = 0.0;
    for (double v : c) ss += (v - mean) * (v - mean);
    const double var = ss / (M - 1.0);
    st.mean += mean / S;
    var_mean += var / M / (S * S);
    pooled += var / S;
    st.n += int64_t(c.size());
  }
  st.se = std::sqrt(var_mean);
  st.sd = std::sqrt(pooled);
  return st;
}

PairedGap paired_gap(const std::vector<std::vector<double>>& a, const std::vector<std::vector<double>>& base) {
  const double S = double(base.size());
  double D = 0.0, Bm = 0.0, var_D = 0.0, var_B = 0.0, cov = 0.0;
  for (size_t s = 0; s < base.size(); ++s) {
    const auto& x = a[s];
    const auto& y = base[s];
    const double M = double(y.size());
    double md = 0.0, mb = 0.0;
    for (size_t i = 0; i < y.size(); ++i) {
      md += x[i] - y[i];
      mb += y[i];
    }
    md /= M;
    mb /= M;
    double sdd = 0.0, sbb = 0.0, sdb = 0.0;
    for (size_t i = 0; i < y.size(); ++i) {
      const double dd = x[i] - y[i] - md, db = y[i] - mb;
      sdd += dd * dd;
      sbb += db * db;
      sdb += dd * db;
    }
    D += md / S;
    Bm += mb / S;
    const double f = 1.0 / ((M - 1.0) * M * S * S);
    var_D += sdd * f;
    var_B += sbb * f;
    cov += sdb * f;
  }
  PairedGap g;
  g.diff = D;
  g.diff_se = std::sqrt(var_D);
  g.pct = 100.0 * D / Bm;
  const double R = D / Bm;
  g.pct_se = 100.0 / std::abs(Bm) * std::sqrt(std::max(0.0, var_D - 2.0 * R * cov + R * R * var_B));
  return g;
}

}  // namespace pirl::control
