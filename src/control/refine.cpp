#include "control/refine.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "control/dynamics.hpp"
#include "core/error.hpp"
#include <atomic>
#include <mutex>

#include "core/parallel_for.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "sampling/normals.hpp"

namespace pirl::control {

namespace {

using streams::kImportanceTag;
using streams::kNaiveTag;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// One replication's rollouts: log-weights −S^û and y = M ∫_t^s dW / (s − t).
struct Rollouts {
  Eigen::VectorXd logw;
  Eigen::MatrixXd Y;  // k × N
};

struct Estimate {
  Eigen::VectorXd v, v_cv;
  double sigma2 = 0.0, sigma2_cv = 0.0, ess = 0.0;
};

// Self-normalised estimate from the first N rollouts (weights in log space).
Estimate estimate(const Rollouts& r, int64_t N, const Eigen::VectorXd& guide_v) {
  const Eigen::VectorXd lw = r.logw.head(N);
  const double mx = lw.maxCoeff();
  Eigen::VectorXd w = (lw.array() - mx).exp().matrix();
  w /= w.sum();
  const auto Y = r.Y.leftCols(N);
  const Eigen::VectorXd e = Y * w;
  const Eigen::VectorXd ybar = Y.rowwise().mean();
  Estimate out;
  out.v = guide_v + e;
  out.v_cv = out.v - ybar;
  const Eigen::MatrixXd dev = Y.colwise() - e;
  const Eigen::MatrixXd dev_bar = Y.colwise() - ybar;
  double s2 = 0.0, s2cv = 0.0;
  for (int64_t i = 0; i < N; ++i) {
    s2 += w[i] * w[i] * dev.col(i).squaredNorm();
    s2cv += (w[i] * dev.col(i) - dev_bar.col(i) / double(N)).squaredNorm();
  }
  out.sigma2 = double(N) * s2;
  out.sigma2_cv = double(N) * s2cv;
  out.ess = 1.0 / (double(N) * w.squaredNorm());
  return out;
}

struct ErrorStats {
  double rmse = 0.0, bias = 0.0, sd = 0.0;
};

ErrorStats error_stats(const std::vector<Eigen::VectorXd>& v, const Eigen::VectorXd& exact) {
  ErrorStats s;
  const double R = double(v.size());
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(exact.size());
  for (const auto& e : v) {
    s.rmse += (e - exact).squaredNorm() / R;
    mean += (e - exact) / R;
  }
  for (const auto& e : v) s.sd += (e - exact - mean).squaredNorm() / std::max(1.0, R - 1.0);
  s.rmse = std::sqrt(s.rmse);
  s.bias = mean.norm();
  s.sd = std::sqrt(s.sd);
  return s;
}

}  // namespace

std::vector<FixedErrorPoint> fixed_error_points(const std::vector<int64_t>& naive_n,
                                                const std::vector<double>& naive_rmse,
                                                const std::vector<int64_t>& is_n, const std::vector<double>& is_rmse) {
  std::vector<FixedErrorPoint> out;
  for (size_t j = 0; j < is_n.size(); ++j) {
    FixedErrorPoint p;
    p.eps = is_rmse[j];
    p.is_n = is_n[j];
    p.naive_n = kNaN;
    const double last_n = double(naive_n.back()), last_e = naive_rmse.back();
    p.naive_n_fit = last_n * (last_e / p.eps) * (last_e / p.eps);
    p.ratio_fit = p.naive_n_fit / double(p.is_n);
    if (naive_rmse.front() <= p.eps) {
      p.how = "naive better at its smallest N";
    } else {
      p.how = "naive not reached: extrapolated";
      for (size_t i = 0; i + 1 < naive_n.size(); ++i) {
        const double e0 = naive_rmse[i], e1 = naive_rmse[i + 1];
        if (e0 >= p.eps && e1 <= p.eps) {
          const double f = e0 == e1 ? 0.0 : (std::log(e0) - std::log(p.eps)) / (std::log(e0) - std::log(e1));
          p.naive_n = std::exp(std::log(double(naive_n[i])) +
                               f * (std::log(double(naive_n[i + 1])) - std::log(double(naive_n[i]))));
          p.how = "interpolated";
          break;
        }
      }
    }
    p.ratio = p.naive_n / double(p.is_n);
    out.push_back(p);
  }
  return out;
}

RefineResult refine_control(const systems::Sde& sde, const systems::FeatureMap& features,
                            const systems::FeatureCost& cost, const Controller& guide, const Controller& exact,
                            const Eigen::Ref<const Eigen::VectorXd>& x, double t, double T, double dt,
                            const RefineOptions& opt, const RunContext& ctx, uint64_t state_index) {
  const int n = sde.dim(), m = sde.noise_dim(), k = features.output_dim();
  if (x.size() != n) throw_input("control.refine", "state of dimension " + std::to_string(x.size()) + ", expected " + std::to_string(n));
  if (opt.replications < 2) throw_input("control.refine.replications", "expected at least 2");
  if (opt.naive_rollouts.empty() || opt.is_rollouts.empty())
    throw_input("control.refine", "expected at least one rollout count per sampler");
  if (!(dt > 0)) throw_input("control.dt", "expected a positive step");
  RefineResult res;
  res.x = x;
  res.xi = features.value(x);
  res.t = t;
  const double span = T - t;
  res.steps = int64_t(std::llround(span / dt));
  if (res.steps < 1 || std::abs(double(res.steps) * dt - span) > 1e-6 * std::max(1.0, span))
    throw_input("control.dt", "dt does not divide the horizon T - t");
  res.window_steps = opt.window > 0 ? int64_t(std::llround(opt.window / dt)) : 1;
  if (res.window_steps < 1 || (opt.window > 0 && std::abs(double(res.window_steps) * dt - opt.window) > 1e-6 * dt))
    throw_input("control.refine.window", "the window must be a whole number of control.dt steps");
  if (res.window_steps > res.steps) throw_input("control.refine.window", "the window exceeds the horizon");
  res.window = double(res.window_steps) * dt;

  // Whitened feature coordinates: M = L⁻¹G, G = J_p(x)σ, GGᵀ = LLᵀ.
  const Eigen::MatrixXd J = feature_jacobian(features, x);
  const Eigen::MatrixXd G = apply_sigma_transpose(sde.sigma(), Eigen::MatrixXd(x), J.transpose()).transpose();  // k×m
  Eigen::LLT<Eigen::MatrixXd> llt(G * G.transpose());
  if (llt.info() != Eigen::Success) throw RuntimeFailure("control.refine: J_p sigma has dependent rows at the state");
  const Eigen::MatrixXd M = llt.matrixL().solve(G);
  const Eigen::MatrixXd X1 = x;
  res.exact = M * exact.control(X1, t).col(0);
  res.guide = M * guide.control(X1, t).col(0);
  res.guide_err = (res.guide - res.exact).norm();

  BatchDynamics dyn(sde, features, cost);
  const double sqdt = std::sqrt(dt);
  const int64_t R = opt.replications;
  if (R > 0xFFFF) throw_input("control.refine.replications", "at most 65535");

  auto run = [&](bool guided, const std::vector<int64_t>& Ns, RefineCurve& curve) {
    Stopwatch clock;
    curve.sampler = guided ? "importance" : "naive";
    curve.rollouts = Ns;
    const int64_t Nmax = *std::max_element(Ns.begin(), Ns.end());
    const int64_t nb = (Nmax + opt.block - 1) / opt.block;
    if (nb > 0xFFFF) throw_input("control.refine.block", "more than 65535 blocks per estimate; raise the block");
    std::vector<Rollouts> reps(static_cast<size_t>(R));
    for (auto& r : reps) {
      r.logw.setZero(Nmax);
      r.Y.setZero(k, Nmax);
    }
    const uint64_t tag = guided ? kImportanceTag : kNaiveTag;
    // A distributed run: rank q runs the blocks q, q + N, ... (each keeps its
    // Philox stream), and the ranks sum their disjoint rollouts.
    const int64_t world = ctx.world_size(), rank = ctx.rank();
    int64_t mine = 0;
    for (int64_t task = rank; task < R * nb; task += world) mine += std::min(opt.block, Nmax - (task % nb) * opt.block);
    Progress progress(std::string("refine ") + curve.sampler, mine, "rollouts", *ctx.log, 1.0, ctx.progress);
    std::atomic<int64_t> done{0};
    std::mutex progress_mutex;
    parallel_for(R * nb, ctx.threads, [&](int64_t task) {
      if (task % world != rank) return;
      const int64_t r = task / nb, b = task % nb;
      const int64_t i0 = b * opt.block, B = std::min(opt.block, Nmax - i0);
      sampling::NormalStream rng(ctx.seed, control_stream(tag, state_index, uint64_t(r), uint64_t(b)));
      Eigen::MatrixXd X = x.replicate(1, B), dW(m, B), dWsum = Eigen::MatrixXd::Zero(m, B);
      Eigen::VectorXd S = Eigen::VectorXd::Zero(B);
      BatchDynamics::Workspace ws;
      Eigen::VectorXd c_prev = dyn.running(dyn.features(X));
      for (int64_t j = 0; j < res.steps; ++j) {
        const double tj = t + double(j) * dt;
        rng.fill(dW.data(), size_t(m) * size_t(B));
        dW *= sqdt;
        if (j < res.window_steps) dWsum += dW;
        Eigen::MatrixXd U;
        if (guided) {
          U = guide.control(X, tj);
          if (!U.allFinite()) throw RuntimeFailure("control.refine: non-finite guide control at t = " + std::to_string(tj));
          S += (0.5 * U.colwise().squaredNorm().transpose()) * dt + (U.cwiseProduct(dW)).colwise().sum().transpose();
        }
        dyn.step(X, guided ? &U : nullptr, dW, dt, ws);
        Eigen::MatrixXd XI = dyn.features(X);
        Eigen::VectorXd cn = dyn.running(XI);
        S += 0.5 * (c_prev + cn) * dt;
        c_prev = std::move(cn);
        if (j + 1 == res.steps) S += dyn.terminal(XI);
      }
      if (!S.allFinite()) throw RuntimeFailure("control.refine: non-finite path cost (reduce control.dt)");
      auto& rep = reps[size_t(r)];
      rep.logw.segment(i0, B) = -S;
      rep.Y.middleCols(i0, B) = (M * dWsum) / res.window;
      const int64_t d = done += B;
      if (ctx.progress) {
        std::lock_guard<std::mutex> lock(progress_mutex);
        progress.update(d);
      }
    });
    if (ctx.progress) progress.finish();
    if (ctx.comm)  // zeros where the other ranks' rollouts are: exact sums
      for (auto& rep : reps) {
        ctx.comm->allreduce_sum(rep.logw.data(), size_t(rep.logw.size()));
        ctx.comm->allreduce_sum(rep.Y.data(), size_t(rep.Y.size()));
      }
    const Eigen::VectorXd gv = guided ? res.guide : Eigen::VectorXd::Zero(k);
    for (int64_t N : Ns) {
      std::vector<Eigen::VectorXd> v, vcv;
      double s2 = 0.0, s2cv = 0.0, ess = 0.0;
      for (const auto& rep : reps) {
        Estimate e = estimate(rep, N, gv);
        v.push_back(e.v);
        vcv.push_back(e.v_cv);
        s2 += e.sigma2 / double(R);
        s2cv += e.sigma2_cv / double(R);
        ess += e.ess / double(R);
      }
      ErrorStats a = error_stats(v, res.exact), c = error_stats(vcv, res.exact);
      curve.rmse.push_back(a.rmse);
      curve.bias.push_back(a.bias);
      curve.sd.push_back(a.sd);
      curve.rmse_cv.push_back(c.rmse);
      curve.bias_cv.push_back(c.bias);
      curve.sd_cv.push_back(c.sd);
      if (N == Nmax) {
        curve.sigma2 = s2;
        curve.sigma2_cv = s2cv;
        curve.ess_fraction = ess;
      }
    }
    curve.total_rollouts = R * Nmax;
    curve.wall_s = clock.seconds();
  };

  run(false, opt.naive_rollouts, res.naive);
  run(true, opt.is_rollouts, res.importance);
  res.variance_ratio = res.naive.sigma2 / res.importance.sigma2;
  res.variance_ratio_cv = res.naive.sigma2_cv / res.importance.sigma2_cv;
  res.fixed_error = fixed_error_points(res.naive.rollouts, res.naive.rmse, res.importance.rollouts, res.importance.rmse);
  res.fixed_error_cv =
      fixed_error_points(res.naive.rollouts, res.naive.rmse_cv, res.importance.rollouts, res.importance.rmse_cv);
  return res;
}

}  // namespace pirl::control
