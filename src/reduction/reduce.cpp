#include "reduction/reduce.hpp"

#include "reduction/coefficients.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <torch/torch.h>

#include "core/device.hpp"
#include "core/error.hpp"
#include "core/rng.hpp"
#include "core/rng_streams.hpp"
#include "core/timer.hpp"

namespace pirl::reduction {

namespace {

double relative_residual(const std::vector<double>& y, const std::vector<double>& f) {
  double scale = 0.0, r = 0.0;
  for (size_t i = 0; i < y.size(); ++i) {
    scale = std::max(scale, std::abs(y[i]));
    r = std::max(r, std::abs(y[i] - f[i]));
  }
  return scale > 0 ? r / scale : r;
}

// Per-state a_i and a_i b_i for one batch of states on a level set.
struct StateCoefficients {
  std::vector<double> a, drift;
};

}  // namespace

Fit1D fit_function(const std::vector<double>& xi, const std::vector<double>& y, ReductionOptions::Fit kind,
                   double tolerance) {
  const size_t n = xi.size();
  TORCH_CHECK(n == y.size() && n > 0, "fit_function: bad sizes");
  double mean = 0.0;
  for (double v : y) mean += v;
  mean /= double(n);
  Fit1D c = Fit1D::constant_fit(mean);
  c.residual = 0.0;
  for (double v : y) c.residual = std::max(c.residual, std::abs(v - mean));
  using Fit = ReductionOptions::Fit;
  if (kind == Fit::constant) return c;
  std::vector<double> fc(n, mean);
  if (kind == Fit::automatic && relative_residual(y, fc) <= tolerance) return c;

  // Least-squares line.
  double mx = 0.0;
  for (double v : xi) mx += v;
  mx /= double(n);
  double sxx = 0.0, sxy = 0.0;
  for (size_t i = 0; i < n; ++i) {
    sxx += (xi[i] - mx) * (xi[i] - mx);
    sxy += (xi[i] - mx) * (y[i] - mean);
  }
  double slope = sxx > 0 ? sxy / sxx : 0.0;
  Fit1D a = Fit1D::affine_fit(slope, mean - slope * mx);
  std::vector<double> fa(n);
  for (size_t i = 0; i < n; ++i) {
    fa[i] = a(xi[i]);
    a.residual = std::max(a.residual, std::abs(y[i] - fa[i]));
  }
  if (kind == Fit::affine) return a;
  if (kind == Fit::automatic && (relative_residual(y, fa) <= tolerance || n < 3)) return a;

  Fit1D t;
  t.kind = Fit1D::Kind::table;
  std::vector<size_t> order(n);
  for (size_t i = 0; i < n; ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](size_t p, size_t q) { return xi[p] < xi[q]; });
  for (size_t i : order) {
    t.grid.push_back(xi[i]);
    t.values.push_back(y[i]);
  }
  return t;
}

namespace {

// What every level set of one feature needs: the problem's parts, the
// run's tensor options (autograd path) and the closed form's rows of W.
struct LevelProbe {
  const systems::Sde& sde;
  const systems::FeatureMap& features;
  const ReductionOptions& options;
  const RunContext& ctx;
  bool closed;
  torch::TensorOptions opts;
  at::Tensor sigma;                         // σ, dense n×m (autograd path only)
  Eigen::VectorXd centre;                   // grid centres: the features not being probed
  std::vector<Eigen::VectorXd> w, At_w;     // rows of W and Aᵀw_i (linear features)
  double cross_max = 0.0;                   // largest cross-diffusion cosine met
  std::vector<std::pair<double, double>> span;  // chebyshev fit: each feature's interval
};

// S states near the level set {p_i = level}: the lifted grid point plus
// Gaussian offsets from the Philox stream of (feature, level).
Eigen::MatrixXd level_states(const LevelProbe& pr, int i, size_t l, double level) {
  Eigen::VectorXd xi = pr.centre;
  xi[i] = level;
  const Eigen::VectorXd x0 = pr.features.lift(xi);
  const int S = pr.options.samples_per_level, n = pr.sde.dim();
  RandomStream rng(pr.ctx.seed, streams::reduction_level(uint64_t(i), uint64_t(l)));
  Eigen::MatrixXd X(S, n);  // one state per row
  for (int s = 0; s < S; ++s)
    for (int j = 0; j < n; ++j) X(s, j) = x0[j] + pr.options.sample_scale * rng.normal();
  return X;
}

// Linear features: the states projected exactly onto the hyperplane, a = ‖σᵀw_i‖².
void closed_form_level(LevelProbe& pr, int i, double level, const Eigen::MatrixXd& X, StateCoefficients& sc,
                       LevelStats& st) {
  const int k = int(pr.w.size());
  const Eigen::VectorXd& wi = pr.w[size_t(i)];
  const double wn2 = wi.squaredNorm();
  const Eigen::VectorXd wsig = pr.sde.sigma().apply_transpose(wi);
  const double a = wsig.squaredNorm();
  for (int j = 0; j < k; ++j) {
    if (j == i) continue;
    const Eigen::VectorXd wj = pr.sde.sigma().apply_transpose(pr.w[size_t(j)]);
    double den = std::sqrt(a * wj.squaredNorm());
    if (den > 0) pr.cross_max = std::max(pr.cross_max, std::abs(wsig.dot(wj)) / den);
  }
  for (int s = 0; s < int(X.rows()); ++s) {
    Eigen::VectorXd x = X.row(s).transpose();
    x += wi * ((level - wi.dot(x)) / wn2);  // exact projection onto the hyperplane
    st.projection_err = std::max(st.projection_err, std::abs(wi.dot(x) - level));
    sc.a[size_t(s)] = a;
    sc.drift[size_t(s)] = pr.sde.is_linear() ? pr.At_w[size_t(i)].dot(x) : wi.dot(pr.sde.drift(x));
  }
}

// Any features: Newton projection onto the level set, then the coefficients
// and the cross-diffusion by autograd.
void autograd_level(LevelProbe& pr, int i, double level, const Eigen::MatrixXd& X, StateCoefficients& sc,
                    LevelStats& st) {
  const int k = pr.features.output_dim(), S = int(X.rows());
  torch::NoGradGuard outer_guard;  // re-enabled locally below
  at::Tensor Xt = matrix_to_tensor(X, pr.opts);
  // Newton projection onto {p_i(x) = level} along ∇p_i.
  for (int it = 0; it < pr.options.projection_iters; ++it) {
    torch::AutoGradMode on(true);
    at::Tensor Xr = Xt.detach().requires_grad_(true);
    at::Tensor P = pr.features.forward(Xr).select(1, i);
    at::Tensor G = torch::autograd::grad({P.sum()}, {Xr})[0];
    at::Tensor r = (P - level).detach();
    double err = r.abs().max().item<double>();
    if (err <= 1e-12 * (1.0 + std::abs(level))) break;
    Xt = (Xr - (r / G.pow(2).sum(1).clamp_min(1e-300)).unsqueeze(1) * G).detach();
  }
  torch::AutoGradMode on(true);
  at::Tensor Xr = Xt.detach().requires_grad_(true);
  at::Tensor P = pr.features.forward(Xr);
  st.projection_err = (P.select(1, i) - level).abs().max().item<double>();
  const FeatureCoefficients co = feature_coefficients(pr.sde, pr.sigma, Xr, P, /*create_graph=*/false, i);
  auto a_acc = co.a.select(1, i).detach().to(torch::kCPU).contiguous();
  auto d_acc = co.drift.select(1, i).detach().to(torch::kCPU).contiguous();
  for (int s = 0; s < S; ++s) {
    sc.a[size_t(s)] = a_acc[s].item<double>();
    sc.drift[size_t(s)] = d_acc[s].item<double>();
  }
  // Cross-diffusion ∇p_iᵀσσᵀ∇p_j at the same states.
  const at::Tensor& Gs = co.sgrad[size_t(i)];
  for (int j = 0; j < k; ++j) {
    if (j == i) continue;
    const at::Tensor& Gjs = co.sgrad[size_t(j)];
    at::Tensor num = (Gs * Gjs).sum(1).abs();
    at::Tensor den = (co.a.select(1, i).detach() * Gjs.pow(2).sum(1)).sqrt().clamp_min(1e-300);
    pr.cross_max = std::max(pr.cross_max, (num / den).max().item<double>());
  }
}

// A non-finite coefficient poisons everything downstream: stop here,
// naming the feature, the level and the sampled state.
void check_finite_coefficients(const StateCoefficients& sc, int i, double level, const std::string& method) {
  const int S = int(sc.a.size());
  for (int s = 0; s < S; ++s)
    if (!std::isfinite(sc.a[size_t(s)]) || !std::isfinite(sc.drift[size_t(s)])) {
      std::ostringstream msg;
      msg << "reduction: non-finite " << (!std::isfinite(sc.a[size_t(s)]) ? "a" : "a*b") << " = "
          << (!std::isfinite(sc.a[size_t(s)]) ? sc.a[size_t(s)] : sc.drift[size_t(s)]) << " for feature " << i + 1
          << " on the level set xi_" << i + 1 << " = " << level << " (sampled state " << s << " of " << S << ", "
          << method << "): the system's drift or sigma overflows there; check system and grid.xi[" << i << "]";
      throw RuntimeFailure(msg.str());
    }
}

void summarise_level(const StateCoefficients& sc, LevelStats& st) {
  const int S = int(sc.a.size());
  st.a_min = *std::min_element(sc.a.begin(), sc.a.end());
  st.a_max = *std::max_element(sc.a.begin(), sc.a.end());
  st.drift_min = *std::min_element(sc.drift.begin(), sc.drift.end());
  st.drift_max = *std::max_element(sc.drift.begin(), sc.drift.end());
  for (int s = 0; s < S; ++s) {
    st.a_mean += sc.a[size_t(s)] / S;
    st.drift_mean += sc.drift[size_t(s)] / S;
  }
}

// Constant or affine within tolerance (relative residual), else the
// Chebyshev interpolant through the values at the Chebyshev points xs of [lo, hi].
Fit1D fit_chebyshev(const std::vector<double>& xs, const std::vector<double>& y, double lo, double hi,
                    double tolerance) {
  for (auto kind : {ReductionOptions::Fit::constant, ReductionOptions::Fit::affine}) {
    Fit1D f = fit_function(xs, y, kind, tolerance);
    std::vector<double> fy(xs.size());
    for (size_t j = 0; j < xs.size(); ++j) fy[j] = f(xs[j]);
    if (relative_residual(y, fy) <= tolerance) return f;
  }
  return Fit1D::chebyshev_fit(lo, hi, y);
}

// Feature i over its level grid: the level statistics and spreads (rep) and
// the fitted α_i, α_iβ_i.
ReducedFeature reduce_feature(LevelProbe& pr, int i, const std::vector<double>& levels, const std::string& method,
                              FeatureReport& rep, int64_t* states) {
  std::vector<double> xs, a_means, d_means;
  double a_scale = 0.0, d_scale = 0.0, a_spread = 0.0, d_spread = 0.0;
  rep.min_a = std::numeric_limits<double>::infinity();
  for (size_t l = 0; l < levels.size(); ++l) {
    const double level = levels[l];
    const Eigen::MatrixXd X = level_states(pr, i, l, level);
    const int S = int(X.rows());
    StateCoefficients sc;
    sc.a.resize(size_t(S));
    sc.drift.resize(size_t(S));
    LevelStats st;
    st.xi = level;
    if (pr.closed)
      closed_form_level(pr, i, level, X, sc, st);
    else
      autograd_level(pr, i, level, X, sc, st);
    check_finite_coefficients(sc, i, level, method);
    summarise_level(sc, st);
    rep.min_a = std::min(rep.min_a, st.a_min);
    a_scale = std::max(a_scale, std::abs(st.a_mean));
    d_scale = std::max(d_scale, std::abs(st.drift_mean));
    a_spread = std::max(a_spread, st.a_max - st.a_min);
    d_spread = std::max(d_spread, st.drift_max - st.drift_min);
    xs.push_back(level);
    a_means.push_back(st.a_mean);
    d_means.push_back(st.drift_mean);
    rep.levels.push_back(st);
    *states += S;
  }
  rep.spread_a = a_scale > 1e-12 ? a_spread / a_scale : a_spread;
  rep.spread_drift = d_scale > 1e-12 ? d_spread / d_scale : d_spread;

  const bool linear = !pr.w.empty();  // linear features (W)
  if (linear && pr.sde.is_linear()) {
    rep.closed_form = true;
    const Eigen::VectorXd& wi = pr.w[size_t(i)];
    const Eigen::VectorXd& atw = pr.At_w[size_t(i)];
    double lambda = wi.dot(atw) / wi.squaredNorm();
    double nrm = atw.norm();
    rep.closed_form_residual = nrm > 0 ? (atw - lambda * wi).norm() / nrm : 0.0;
  }

  const ReductionOptions& options = pr.options;
  ReducedFeature rf;
  if (options.fit == ReductionOptions::Fit::chebyshev) {
    const auto [lo, hi] = pr.span[size_t(i)];
    rf.alpha = fit_chebyshev(xs, a_means, lo, hi, options.fit_tolerance);
    rf.drift = fit_chebyshev(xs, d_means, lo, hi, options.fit_tolerance);
  } else {
    rf.alpha = fit_function(xs, a_means, options.fit, options.fit_tolerance);
    rf.drift = fit_function(xs, d_means, options.fit, options.fit_tolerance);
  }
  rf.alpha.spread = rep.spread_a;
  rf.drift.spread = rep.spread_drift;
  if (rep.closed_form && rep.closed_form_residual <= options.tolerance) {
    // Exact closed form: α = ‖σᵀw‖², αβ = λ ξ.
    const Eigen::VectorXd& wi = pr.w[size_t(i)];
    double a = pr.sde.sigma().apply_transpose(wi).squaredNorm();
    double lambda = wi.dot(pr.At_w[size_t(i)]) / wi.squaredNorm();
    rf.alpha = Fit1D::constant_fit(a);
    rf.alpha.spread = rep.spread_a;
    rf.drift = Fit1D::affine_fit(lambda, 0.0);
    rf.drift.spread = rep.spread_drift;
  }
  return rf;
}

// Why the reduction is not exact (Assumptions 1 and 2); false if it is not.
bool assumption_notes(ReductionSummary& summary, const ReductionOptions& options, double cross_max) {
  bool exact = cross_max <= options.tolerance;
  if (!exact) {
    std::ostringstream s;
    s << "features are correlated: cross-diffusion " << cross_max << " > tolerance " << options.tolerance;
    summary.notes.push_back(s.str());
  }
  for (size_t i = 0; i < summary.features.size(); ++i) {
    const auto& rep = summary.features[i];
    std::ostringstream s;
    if (rep.spread_a > options.tolerance) {
      s << "feature " << i + 1 << ": a varies on level sets (relative spread " << rep.spread_a << ")";
      summary.notes.push_back(s.str());
      exact = false;
    }
    if (rep.spread_drift > options.tolerance) {
      std::ostringstream d;
      d << "feature " << i + 1 << ": a*b varies on level sets (relative spread " << rep.spread_drift << ")";
      summary.notes.push_back(d.str());
      exact = false;
    }
    if (!(rep.min_a > 0)) {
      std::ostringstream d;
      d << "feature " << i + 1 << ": a(x) is not positive (min " << rep.min_a << "), Assumption 2 fails";
      summary.notes.push_back(d.str());
      exact = false;
    }
  }
  return exact;
}

}  // namespace

ReductionSummary reduce(const systems::Sde& sde, const systems::FeatureMap& features,
                        const systems::FeatureCost& cost, ProblemKind problem,
                        const std::vector<std::vector<double>>& levels,
                        const ReductionOptions& options, const RunContext& ctx) {
  Stopwatch clock;
  const int n = sde.dim();
  const int k = features.output_dim();
  TORCH_CHECK(int(levels.size()) == k, "reduce: need one level grid per feature");
  TORCH_CHECK(features.input_dim() == n, "reduce: feature map input dimension mismatch");

  const auto* W = features.linear_weights();
  bool closed = W != nullptr && options.method != ReductionOptions::Method::autograd && !sde.sigma().state_dependent();
  if (options.method == ReductionOptions::Method::closed_form && W == nullptr)
    throw InputError("reduction.method: \"closed_form\" needs linear features");

  ReductionSummary summary;
  summary.method = closed ? "closed_form" : "autograd";
  summary.tolerance = options.tolerance;
  summary.seed = ctx.seed;
  summary.model.problem = problem;
  summary.model.cost = cost;
  summary.features.resize(size_t(k));

  // σ as a dense n×m matrix only for the autograd path: for diagonal kinds it
  // is n×n, 800 MB at n = 10,000, and the closed form never needs it.
  // The autograd path runs on the run's device.
  LevelProbe pr{sde, features, options, ctx, closed, run_options(ctx, torch::kFloat64), {}, {}, {}, {}};
  // Beyond n = 64 a scalar or diagonal σ stays a vector (coefficients.hpp).
  const bool diagonal_sigma = sde.sigma().kind() == systems::DiffusionSpec::Kind::scalar ||
                              sde.sigma().kind() == systems::DiffusionSpec::Kind::diagonal;
  if (!closed && !sde.sigma().state_dependent() && !(diagonal_sigma && n > 64))
    pr.sigma = matrix_to_tensor(sde.sigma().matrix(), pr.opts);
  // Centre of each feature's grid, used for the features not being probed.
  pr.centre.resize(k);
  for (int i = 0; i < k; ++i) {
    const auto& g = levels[size_t(i)];
    pr.centre[i] = g.empty() ? 0.0 : 0.5 * (g.front() + g.back());
  }
  // Dense rows of W and derived closed-form quantities.
  if (W != nullptr) {
    pr.w.resize(size_t(k));
    pr.At_w.resize(size_t(k));
    for (int i = 0; i < k; ++i) {
      pr.w[size_t(i)] = Eigen::VectorXd(W->row(i).transpose());
      if (sde.is_linear()) pr.At_w[size_t(i)] = sde.A().apply_transpose(pr.w[size_t(i)]);
    }
  }
  // Chebyshev fits: the levels are the Chebyshev points of the widened range.
  std::vector<std::vector<double>> cheb_levels;
  if (options.fit == ReductionOptions::Fit::chebyshev) {
    for (int i = 0; i < k; ++i) {
      const auto& g = levels[size_t(i)];
      TORCH_CHECK(!g.empty(), "reduce: empty level grid");
      const double glo = *std::min_element(g.begin(), g.end()), ghi = *std::max_element(g.begin(), g.end());
      const double w = std::max(ghi - glo, 1e-6 * (1.0 + std::abs(glo)));
      const auto [flo, fhi] = features.range(i);
      const double lo = std::max(flo, glo - options.chebyshev_extend * w);
      const double hi = std::min(fhi, ghi + options.chebyshev_extend * w);
      pr.span.emplace_back(lo, hi);
      cheb_levels.push_back(Fit1D::chebyshev_nodes(lo, hi, options.chebyshev_points));
    }
  }
  const auto& level_sets = cheb_levels.empty() ? levels : cheb_levels;
  for (int i = 0; i < k; ++i) {
    summary.model.features.push_back(
        reduce_feature(pr, i, level_sets[size_t(i)], summary.method, summary.features[size_t(i)], &summary.states_sampled));
    std::tie(summary.model.features.back().lower, summary.model.features.back().upper) = features.range(i);
  }
  summary.model.cross_diffusion = pr.cross_max;
  summary.model.exact = assumption_notes(summary, options, pr.cross_max);
  summary.wall_s = clock.seconds();
  return summary;
}

}  // namespace pirl::reduction
