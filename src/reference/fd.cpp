#include "reference/fd.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <sstream>
#include <string>

#include "core/error.hpp"

namespace pirl::reference {

using reduction::ProblemKind;
using reduction::ReducedFeature;
using reduction::ReducedModel;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Per-node data of a feature-space problem, in the form shared by value and
// safety: initial data G0, reaction c (value: r; safety: 0), and Dirichlet
// nodes whose value is the frozen-state G0·exp(−τ c).
struct NodeData {
  std::vector<double> g0, c;
  std::vector<char> fixed;
  void resize(size_t n) {
    g0.assign(n, 0.0);
    c.assign(n, 0.0);
    fixed.assign(n, 0);
  }
  double frozen(size_t i, double tau) const { return c[i] == 0.0 ? g0[i] : g0[i] * std::exp(-tau * c[i]); }
};

// L u_i = lo_i u_{i−1} + di_i u_i + up_i u_{i+1}: ½α u'' + αβ u' at the
// interior nodes of one feature's grid (reaction excluded).
struct AxisOperator {
  std::vector<double> x, lo, di, up;
};

// 3-point stencil of ½α u'' + αβ u' with neighbours at distances hm, hp
// (D = ½α, b = αβ): central where the cell Péclet number allows, upwind beyond.
void stencil(double hm, double hp, double D, double b, double* lo, double* di, double* up) {
  *lo = 2.0 * D / (hm * (hm + hp));
  *up = 2.0 * D / (hp * (hm + hp));
  *di = -*lo - *up;
  if (std::abs(b) * std::max(hm, hp) <= 2.0 * D) {
    *lo += -b * hp / (hm * (hm + hp));
    *di += b * (hp - hm) / (hm * hp);
    *up += b * hm / (hp * (hm + hp));
  } else if (b > 0) {
    *di -= b / hp;
    *up += b / hp;
  } else {
    *di += b / hm;
    *lo -= b / hm;
  }
}

AxisOperator make_operator(const ReducedFeature& f, std::vector<double> x) {
  AxisOperator op;
  const size_t n = x.size();
  op.lo.assign(n, 0.0);
  op.di.assign(n, 0.0);
  op.up.assign(n, 0.0);
  for (size_t i = 1; i + 1 < n; ++i)
    stencil(x[i] - x[i - 1], x[i + 1] - x[i], 0.5 * f.alpha(x[i]), f.drift(x[i]), &op.lo[i], &op.di[i], &op.up[i]);
  op.x = std::move(x);
  return op;
}

// The row of a node on a natural boundary of the feature's range (the
// lower end when `lower`), where the paths never cross: a reflecting
// (Neumann) condition through a mirrored ghost node, u_{−1} = u_1, for the
// diffusion, and the drift upwinded into the domain (dropped when it points
// out, where the reflection cancels it). Where α vanishes (ξ = ‖x‖² at 0)
// the row is the degenerate PDE u_τ = αβ u_ξ − r u itself, which needs no
// boundary data when αβ points inward (Fichera).
void natural_row(const ReducedFeature& f, AxisOperator& op, bool lower) {
  const size_t n = op.x.size(), i = lower ? 0 : n - 1, j = lower ? 1 : n - 2;
  const double h = std::abs(op.x[j] - op.x[i]);
  const double D = 0.5 * std::max(0.0, f.alpha(op.x[i])), b = f.drift(op.x[i]);
  const double inward = lower ? std::max(b, 0.0) : std::max(-b, 0.0);
  const double w = 2.0 * D / (h * h) + inward / h;
  op.lo[i] = op.up[i] = 0.0;
  (lower ? op.up[i] : op.lo[i]) = w;
  op.di[i] = -w;
}

// Per-node coefficients of the two directions on an N1×N2 grid.
struct GridOperator {
  std::vector<double> lo1, di1, up1, lo2, di2, up2;
};

// Thomas algorithm; a, b, c are sub-, main and super-diagonal (overwritten).
void solve_tridiagonal(std::vector<double>& a, std::vector<double>& b, std::vector<double>& c,
                       std::vector<double>& d) {
  const size_t n = d.size();
  for (size_t i = 1; i < n; ++i) {
    const double m = a[i] / b[i - 1];
    b[i] -= m * c[i - 1];
    d[i] -= m * d[i - 1];
  }
  d[n - 1] /= b[n - 1];
  for (size_t i = n - 1; i-- > 0;) d[i] = (d[i] - c[i] * d[i + 1]) / b[i];
}

// Time steps: at most dt_max, landing on every snapshot; the first
// ceil(rannacher/2) steps are split into two implicit half steps.
struct Step {
  double tau_new, dt, theta;
  int snapshot;  // index of the snapshot reached after this step, or −1
};

std::vector<Step> plan_steps(const std::vector<double>& taus, double dt_max, int rannacher, int* full_steps) {
  std::vector<Step> steps;
  int count = 0;
  const int split = (rannacher + 1) / 2;
  for (size_t k = 1; k < taus.size(); ++k) {
    const double len = taus[k] - taus[k - 1];
    const long m = std::max(1L, long(std::ceil(len / dt_max - 1e-9)));
    const double dt = len / double(m);
    for (long s = 0; s < m; ++s) {
      const double tau_new = s + 1 == m ? taus[k] : taus[k - 1] + dt * double(s + 1);
      const int snap = s + 1 == m ? int(k) : -1;
      if (count < split) {
        steps.push_back({tau_new - 0.5 * dt, 0.5 * dt, 1.0, -1});
        steps.push_back({tau_new, 0.5 * dt, 1.0, snap});
      } else {
        steps.push_back({tau_new, dt, 0.5, snap});
      }
      ++count;
    }
  }
  if (full_steps) *full_steps = count;
  return steps;
}

// Solves one feature's problem; returns the full grid at every snapshot.
std::vector<std::vector<double>> solve_1d(const AxisOperator& op, const NodeData& nd,
                                          const std::vector<Step>& steps, size_t snapshots) {
  const size_t n = op.x.size();
  std::vector<std::vector<double>> snaps(snapshots);
  std::vector<double> u = nd.g0, a(n), b(n), c(n), d(n);
  snaps[0] = u;
  for (const Step& st : steps) {
    const double ex = (1.0 - st.theta) * st.dt, im = st.theta * st.dt;
    for (size_t i = 0; i < n; ++i) {
      if (nd.fixed[i]) {
        a[i] = c[i] = 0.0;
        b[i] = 1.0;
        d[i] = nd.frozen(i, st.tau_new);
        continue;
      }
      const double di = op.di[i] - nd.c[i];
      const double Lu = (i > 0 ? op.lo[i] * u[i - 1] : 0.0) + di * u[i] + (i + 1 < n ? op.up[i] * u[i + 1] : 0.0);
      a[i] = -im * op.lo[i];
      b[i] = 1.0 - im * di;
      c[i] = -im * op.up[i];
      d[i] = u[i] + ex * Lu;
    }
    solve_tridiagonal(a, b, c, d);
    u.swap(d);
    if (st.snapshot >= 0) snaps[size_t(st.snapshot)] = u;
  }
  return snaps;
}

// Douglas ADI on an N1×N2 grid (row-major, index i*N2 + j). The reaction is
// split evenly between the two directions.
std::vector<std::vector<double>> solve_2d(size_t n1, size_t n2, const GridOperator& g, const NodeData& nd,
                                          const std::vector<Step>& steps, size_t snapshots,
                                          const std::function<std::vector<double>(const std::vector<double>&)>& keep) {
  const size_t N = n1 * n2;
  std::vector<std::vector<double>> snaps(snapshots);
  std::vector<double> u = nd.g0, L1(N), L2(N), y(N);
  snaps[0] = keep(u);
  std::vector<double> a(n2), b(n2), c(n2), d(n2), A(N), B(N), C(N);
  for (const Step& st : steps) {
    const double dt = st.dt, th = st.theta * st.dt;
    for (size_t i = 0; i < n1; ++i)
      for (size_t j = 0; j < n2; ++j) {
        const size_t k = i * n2 + j;
        if (nd.fixed[k]) {
          L1[k] = L2[k] = 0.0;
          continue;
        }
        const double half_c = 0.5 * nd.c[k];
        L1[k] = g.lo1[k] * u[k - n2] + (g.di1[k] - half_c) * u[k] + g.up1[k] * u[k + n2];
        L2[k] = g.lo2[k] * u[k - 1] + (g.di2[k] - half_c) * u[k] + g.up2[k] * u[k + 1];
      }
    // Sweep along ξ1 for every j: (I − θdt L1) Y1 = U + dt(L1 + L2)U − θdt L1 U.
    // All n2 systems are eliminated together, row by row, so that memory is
    // walked contiguously.
    for (size_t i = 0; i < n1; ++i)
      for (size_t j = 0; j < n2; ++j) {
        const size_t k = i * n2 + j;
        if (nd.fixed[k]) {
          A[k] = C[k] = 0.0;
          B[k] = 1.0;
          y[k] = nd.frozen(k, st.tau_new);
          continue;
        }
        A[k] = -th * g.lo1[k];
        B[k] = 1.0 - th * (g.di1[k] - 0.5 * nd.c[k]);
        C[k] = -th * g.up1[k];
        y[k] = u[k] + dt * (L1[k] + L2[k]) - th * L1[k];
      }
    for (size_t i = 1; i < n1; ++i)
      for (size_t j = 0; j < n2; ++j) {
        const size_t k = i * n2 + j;
        const double m = A[k] / B[k - n2];
        B[k] -= m * C[k - n2];
        y[k] -= m * y[k - n2];
      }
    for (size_t j = 0; j < n2; ++j) y[(n1 - 1) * n2 + j] /= B[(n1 - 1) * n2 + j];
    for (size_t i = n1 - 1; i-- > 0;)
      for (size_t j = 0; j < n2; ++j) {
        const size_t k = i * n2 + j;
        y[k] = (y[k] - C[k] * y[k + n2]) / B[k];
      }
    // Sweep along ξ2 for every i: (I − θdt L2) U_new = Y1 − θdt L2 U.
    for (size_t i = 0; i < n1; ++i) {
      for (size_t j = 0; j < n2; ++j) {
        const size_t k = i * n2 + j;
        if (nd.fixed[k]) {
          a[j] = c[j] = 0.0;
          b[j] = 1.0;
          d[j] = nd.frozen(k, st.tau_new);
          continue;
        }
        a[j] = -th * g.lo2[k];
        b[j] = 1.0 - th * (g.di2[k] - 0.5 * nd.c[k]);
        c[j] = -th * g.up2[k];
        d[j] = y[k] - th * L2[k];
      }
      solve_tridiagonal(a, b, c, d);
      for (size_t j = 0; j < n2; ++j) u[i * n2 + j] = d[j];
    }
    if (st.snapshot >= 0) snaps[size_t(st.snapshot)] = keep(u);
  }
  return snaps;
}

// 4-point Lagrange weights at ξ on grid x; `first` receives the first node.
void cubic_weights(const std::vector<double>& x, double xi, size_t* first, double w[4]) {
  const size_t n = x.size();
  size_t i = size_t(std::upper_bound(x.begin(), x.end(), xi) - x.begin());
  i = i == 0 ? 0 : i - 1;  // x[i] <= xi < x[i+1]
  size_t s = i == 0 ? 0 : i - 1;
  if (s + 4 > n) s = n >= 4 ? n - 4 : 0;
  const size_t m = std::min<size_t>(4, n);
  for (size_t p = 0; p < 4; ++p) w[p] = 0.0;
  for (size_t p = 0; p < m; ++p) {
    double l = 1.0;
    for (size_t q = 0; q < m; ++q)
      if (q != p) l *= (xi - x[s + q]) / (x[s + p] - x[s + q]);
    w[p] = l;
  }
  *first = s;
}

// Snapshot bracket of τ and the linear weight of the later one.
void time_bracket(const std::vector<double>& taus, double tau, size_t* k, double* w) {
  const double tol = 1e-9 * std::max(1.0, taus.back());
  if (tau < -tol || tau > taus.back() + tol)
    throw RuntimeFailure("reference: horizon " + std::to_string(tau) + " outside the solved [0, " +
                         std::to_string(taus.back()) + "]");
  tau = std::clamp(tau, 0.0, taus.back());
  size_t i = size_t(std::upper_bound(taus.begin(), taus.end(), tau) - taus.begin());
  i = i == 0 ? 0 : i - 1;
  if (i + 1 >= taus.size()) i = taus.size() >= 2 ? taus.size() - 2 : 0;
  *k = i;
  *w = taus.size() < 2 ? 0.0 : (tau - taus[i]) / (taus[i + 1] - taus[i]);
}

void check_inside(const std::vector<double>& x, double xi, int feature) {
  const double tol = 1e-9 * std::max(1.0, x.back() - x.front());
  if (xi < x.front() - tol || xi > x.back() + tol) {
    std::ostringstream s;
    s << "reference: xi_" << feature + 1 << " = " << xi << " outside the solved range [" << x.front() << ", "
      << x.back() << "]";
    throw RuntimeFailure(s.str());
  }
}

// Extent of one feature's truncated domain (see fd.hpp).
std::pair<double, double> reach(const ReducedFeature& f, double T, double rlo, double rhi, double nsd,
                                bool* natural_lo = nullptr, bool* natural_hi = nullptr) {
  double mlo = std::min(rlo, rhi), mhi = std::max(rlo, rhi);
  for (double start : {rlo, rhi}) {
    const int n = 400;
    const double h = T / n;
    double x = start;
    for (int s = 0; s < n; ++s) {
      const double k1 = f.drift(x), k2 = f.drift(x + 0.5 * h * k1), k3 = f.drift(x + 0.5 * h * k2),
                   k4 = f.drift(x + h * k3);
      x += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4);
      if (!std::isfinite(x)) throw RuntimeFailure("reference: drift path of a feature diverges within T");
      mlo = std::min(mlo, x);
      mhi = std::max(mhi, x);
    }
  }
  double sd = 0.0, alpha_max = 0.0;
  for (int iter = 0; iter < 3; ++iter) {
    const double lo = mlo - nsd * sd, hi = mhi + nsd * sd;
    double slope = 0.0;
    alpha_max = 0.0;
    for (int s = 0; s <= 200; ++s) {
      const double x = lo + (hi - lo) * s / 200.0;
      slope = std::max(slope, f.drift.derivative(x));
      alpha_max = std::max(alpha_max, f.alpha(x));
    }
    const double var = slope > 1e-12 ? alpha_max * std::expm1(2.0 * slope * T) / (2.0 * slope) : alpha_max * T;
    sd = std::sqrt(var);
  }
  if (!(sd > 0.0) || !std::isfinite(sd))
    throw RuntimeFailure("reference: a feature has no positive diffusion over the region");
  double lo = mlo - nsd * sd, hi = mhi + nsd * sd;
  // A natural boundary of the feature ends the domain exactly (see
  // natural_row); elsewhere stop where α vanishes: the PDE degenerates there.
  if (natural_lo) *natural_lo = std::isfinite(f.lower) && lo <= f.lower;
  if (natural_hi) *natural_hi = std::isfinite(f.upper) && hi >= f.upper;
  if (natural_lo && *natural_lo) lo = f.lower;
  if (natural_hi && *natural_hi) hi = f.upper;
  const double c = 0.5 * (rlo + rhi), floor = 1e-12 * alpha_max;
  for (int s = 1; s <= 2000 && !(natural_hi && *natural_hi); ++s) {
    const double x = c + (hi - c) * s / 2000.0;
    if (f.alpha(x) <= floor) {
      hi = c + (hi - c) * (s - 1) / 2000.0;
      break;
    }
  }
  for (int s = 1; s <= 2000 && !(natural_lo && *natural_lo); ++s) {
    const double x = c + (lo - c) * s / 2000.0;
    if (f.alpha(x) <= floor) {
      lo = c + (lo - c) * (s - 1) / 2000.0;
      break;
    }
  }
  return {lo, hi};
}

// One feature's interval of the safe set from barrier pieces that involve
// only that feature: c ξ + d >= 0.
struct Bounds {
  double lo = -kInf, hi = kInf;
};

// Per-feature bounds; `separable` is false when some piece couples features,
// `empty` when a constant piece is <= 0 (nothing is safe).
std::vector<Bounds> barrier_bounds(const systems::CostSpec& spec, int k, bool* separable, bool* empty) {
  std::vector<Bounds> b(static_cast<size_t>(k));
  *separable = true;
  *empty = false;
  for (Eigen::Index r = 0; r < spec.C.rows(); ++r) {
    int nz = 0, idx = -1;
    for (Eigen::Index i = 0; i < spec.C.cols(); ++i)
      if (spec.C(r, i) != 0.0) ++nz, idx = int(i);
    if (nz == 0) {
      if (spec.d[r] <= 0.0) *empty = true;
    } else if (nz > 1) {
      *separable = false;
    } else {
      const double cc = spec.C(r, idx), x = -spec.d[r] / cc;
      auto& bb = b[size_t(idx)];
      if (cc > 0) bb.lo = std::max(bb.lo, x);
      else bb.hi = std::min(bb.hi, x);
    }
  }
  return b;
}

// A problem module's barrier b(ξ) of one feature: the safe interval around
// the region, where b changes sign nearest to it (scan, then bisection).
Bounds module_barrier_bounds(const ReducedModel& model, const std::vector<double>& axis, bool* empty) {
  Bounds b;
  const double rlo = *std::min_element(axis.begin(), axis.end()), rhi = *std::max_element(axis.begin(), axis.end());
  const double w = std::max(rhi - rlo, 1.0), c = 0.5 * (rlo + rhi);
  auto bar = [&](double x) { return model.cost.barrier(Eigen::VectorXd::Constant(1, x)); };
  *empty = false;
  if (bar(c) <= 0.0) {
    *empty = true;
    return b;
  }
  const double lower = model.features[0].lower, upper = model.features[0].upper;
  for (int dir : {1, -1}) {
    double prev = c;
    for (int s = 1; s <= 4000; ++s) {
      double x = c + dir * w * 0.005 * s;
      if (dir < 0 && x < lower) break;
      if (dir > 0 && x > upper) break;
      if (bar(x) <= 0.0) {
        double a = prev, z = x;  // b(a) > 0 >= b(z)
        for (int it = 0; it < 100; ++it) {
          const double m = 0.5 * (a + z);
          (bar(m) > 0.0 ? a : z) = m;
        }
        (dir > 0 ? b.hi : b.lo) = 0.5 * (a + z);
        break;
      }
      prev = x;
    }
  }
  return b;
}

// Grid of one feature: domain from reach() cut at aligned barriers.
struct FeatureGrid {
  std::vector<double> x;
  bool lo_barrier = false, hi_barrier = false;
  bool lo_natural = false, hi_natural = false;  // an end of the feature's range (no boundary data)
};

FeatureGrid feature_grid(const ReducedFeature& f, double T, const std::vector<double>& axis, const Bounds& bnd,
                         const ReferenceOptions& opt) {
  if (axis.empty()) throw InputError("grid.xi: every feature needs at least one value");
  double rlo = *std::min_element(axis.begin(), axis.end()), rhi = *std::max_element(axis.begin(), axis.end());
  // Data beyond a barrier is outside the safe set: F = 0 there, nothing to solve.
  double slo = std::max(rlo, std::isfinite(bnd.lo) ? bnd.lo : rlo);
  double shi = std::min(rhi, std::isfinite(bnd.hi) ? bnd.hi : rhi);
  if (slo > shi) slo = shi = std::isfinite(bnd.hi) && rlo >= bnd.hi ? bnd.hi : bnd.lo;
  FeatureGrid g;
  auto [lo, hi] = reach(f, T, slo, shi, opt.far_field_sd, &g.lo_natural, &g.hi_natural);
  double flo = slo, fhi = shi;
  if (bnd.lo >= lo) {
    lo = bnd.lo;
    g.lo_barrier = true;
    g.lo_natural = false;
    flo = bnd.lo;  // F varies most between the data and the barrier
  }
  if (bnd.hi <= hi) {
    hi = bnd.hi;
    g.hi_barrier = true;
    g.hi_natural = false;
    fhi = bnd.hi;
  }
  if (!(hi > lo)) throw RuntimeFailure("reference: empty finite-difference domain for a feature");
  g.x = stretched_grid(lo, hi, std::max(flo, lo), std::min(fhi, hi), opt.fd_points);
  return g;
}

std::vector<double> snapshot_horizons(ProblemKind kind, double T, const std::vector<double>& times) {
  std::vector<double> taus = {0.0, T};
  for (double t : times) {
    const double tau = kind == ProblemKind::value ? T - t : t;
    if (tau >= -1e-12 && tau <= T + 1e-12) taus.push_back(std::clamp(tau, 0.0, T));
  }
  std::sort(taus.begin(), taus.end());
  std::vector<double> out;
  for (double v : taus)
    if (out.empty() || v - out.back() > 1e-12 * std::max(1.0, T)) out.push_back(v);
    else out.back() = v == T ? T : out.back();
  return out;
}

double min_spacing(const std::vector<double>& x) {
  double h = kInf;
  for (size_t i = 1; i < x.size(); ++i) h = std::min(h, x[i] - x[i - 1]);
  return h;
}

// Product of 1-D solutions.
class ProductFd : public ExactSolution {
 public:
  struct Factor {
    int feature;
    std::vector<double> x;
    std::vector<std::vector<double>> snaps;
  };
  ProductFd(const ReducedModel& m, double T, std::vector<double> taus, std::vector<Factor> f, bool empty)
      : model_(m), T_(T), taus_(std::move(taus)), factors_(std::move(f)), empty_(empty) {}

  double value(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const override {
    const bool safety = model_.problem == ProblemKind::safety;
    if (safety && (empty_ || model_.cost.barrier(xi) <= 0.0)) return 0.0;
    const double tau = safety ? t : T_ - t;
    size_t k;
    double wt;
    time_bracket(taus_, tau, &k, &wt);
    double v = 1.0;
    for (const auto& f : factors_) {
      const double x = xi[f.feature];
      check_inside(f.x, x, f.feature);
      size_t s;
      double w[4];
      cubic_weights(f.x, x, &s, w);
      double a = 0.0, b = 0.0;
      for (size_t p = 0; p < 4 && s + p < f.x.size(); ++p) {
        a += w[p] * f.snaps[k][s + p];
        if (taus_.size() > 1) b += w[p] * f.snaps[k + 1][s + p];
      }
      v *= taus_.size() > 1 ? (1 - wt) * a + wt * b : a;
    }
    return v;
  }

  void set_summary(ReferenceSummary s) { summary_ = std::move(s); }

 private:
  ReducedModel model_;
  double T_;
  std::vector<double> taus_;
  std::vector<Factor> factors_;
  bool empty_;
};

// One 2-D grid; snapshots kept on the sub-block that covers the region.
class GridFd : public ExactSolution {
 public:
  GridFd(const ReducedModel& m, double T, std::vector<double> taus, std::vector<double> x, std::vector<double> y,
         std::vector<std::vector<double>> snaps)
      : model_(m), T_(T), taus_(std::move(taus)), x_(std::move(x)), y_(std::move(y)), snaps_(std::move(snaps)) {}

  double value(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const override {
    const bool safety = model_.problem == ProblemKind::safety;
    if (safety && model_.cost.barrier(xi) <= 0.0) return 0.0;
    const double tau = safety ? t : T_ - t;
    size_t k;
    double wt;
    time_bracket(taus_, tau, &k, &wt);
    check_inside(x_, xi[0], 0);
    check_inside(y_, xi[1], 1);
    size_t si, sj;
    double wi[4], wj[4];
    cubic_weights(x_, xi[0], &si, wi);
    cubic_weights(y_, xi[1], &sj, wj);
    const size_t ny = y_.size();
    auto at = [&](size_t snap) {
      double v = 0.0;
      for (size_t p = 0; p < 4 && si + p < x_.size(); ++p)
        for (size_t q = 0; q < 4 && sj + q < ny; ++q) v += wi[p] * wj[q] * snaps_[snap][(si + p) * ny + sj + q];
      return v;
    };
    return taus_.size() > 1 ? (1 - wt) * at(k) + wt * at(k + 1) : at(k);
  }

  void set_summary(ReferenceSummary s) { summary_ = std::move(s); }

 private:
  ReducedModel model_;
  double T_;
  std::vector<double> taus_, x_, y_;
  std::vector<std::vector<double>> snaps_;
};

}  // namespace

std::vector<double> stretched_grid(double lo, double hi, double focus_lo, double focus_hi, int points) {
  if (points < 4) throw InputError("reference.fd_points: expected >= 4, got " + std::to_string(points));
  const double c = 0.5 * (focus_lo + focus_hi);
  // K sets the width of the nearly uniform core; the floor keeps the far
  // spacing bounded when the focus is a single point.
  const double K = std::max(0.5 * (focus_hi - focus_lo), 2e-3 * (hi - lo));
  const double c1 = std::asinh((lo - c) / K), c2 = std::asinh((hi - c) / K);
  std::vector<double> x(static_cast<size_t>(points));
  for (int j = 0; j < points; ++j) x[size_t(j)] = c + K * std::sinh(c1 + (c2 - c1) * j / double(points - 1));
  x.front() = lo;
  x.back() = hi;
  return x;
}

namespace {

// What both solvers share: the model, its barrier bounds, the horizons and
// the time steps, and the summary they complete.
struct FdSetup {
  const ReducedModel& model;
  double T;
  const std::vector<std::vector<double>>& region;
  const ReferenceOptions& opt;
  bool safety = false, separable = true, empty = false;
  std::vector<Bounds> bounds{};
  std::vector<double> taus{};
  std::vector<Step> steps{};
};

// Product of 1-D solutions, one per feature (features with no barrier piece
// contribute a factor 1 to a safety problem and are skipped).
std::unique_ptr<ExactSolution> solve_product(const FdSetup& su, ReferenceSummary sum) {
  const auto& model = su.model;
  const auto& spec = model.cost.spec();
  sum.method = ReferenceSolver::fd_1d_product;
  sum.reason = su.safety ? "each barrier piece involves one feature: F is the product of 1-D survival probabilities"
                         : su.separable ? "the cost is a sum over features: phi is the product of 1-D solutions"
                                        : "one feature: the 1-D solution";
  std::vector<ProductFd::Factor> factors;
  for (int i = 0; i < model.k(); ++i) {
    const auto& f = model.features[size_t(i)];
    const Bounds& b = su.bounds[size_t(i)];
    if (su.safety && !std::isfinite(b.lo) && !std::isfinite(b.hi)) continue;
    FeatureGrid g = feature_grid(f, su.T, su.region[size_t(i)], b, su.opt);
    const size_t n = g.x.size();
    NodeData nd;
    nd.resize(n);
    for (size_t j = 0; j < n; ++j) {
      const double x = g.x[j];
      if (su.safety) {
        nd.g0[j] = 1.0;
      } else if (spec.kind == systems::CostSpec::Kind::quadratic) {
        nd.c[j] = spec.weights[i] * x * x;
        nd.g0[j] = std::exp(-spec.terminal_weights[i] * x * x);
      } else {  // k = 1 with any cost
        const Eigen::VectorXd xi = Eigen::VectorXd::Constant(1, x);
        nd.c[j] = model.cost.running(xi);
        nd.g0[j] = std::exp(-model.cost.terminal(xi));
      }
    }
    nd.fixed.front() = g.lo_natural ? 0 : 1;
    nd.fixed.back() = g.hi_natural ? 0 : 1;
    if (g.lo_barrier) nd.g0.front() = 0.0;
    if (g.hi_barrier) nd.g0.back() = 0.0;
    AxisOperator op = make_operator(f, g.x);
    if (g.lo_natural) natural_row(f, op, true);
    if (g.hi_natural) natural_row(f, op, false);
    auto snaps = solve_1d(op, nd, su.steps, su.taus.size());
    sum.fd_points.push_back(int(n));
    sum.fd_domain.emplace_back(g.x.front(), g.x.back());
    sum.fd_min_spacing.push_back(min_spacing(g.x));
    factors.push_back({i, std::move(op.x), std::move(snaps)});
  }
  auto sol = std::make_unique<ProductFd>(model, su.T, su.taus, std::move(factors), su.empty);
  sol->set_summary(std::move(sum));
  return sol;
}

// Initial data, reaction and Dirichlet nodes of the 2-D grid g1 × g2.
NodeData grid_nodes(const FdSetup& su, const FeatureGrid& g1, const FeatureGrid& g2) {
  const size_t n1 = g1.x.size(), n2 = g2.x.size();
  NodeData nd;
  nd.resize(n1 * n2);
  Eigen::Vector2d xi;
  for (size_t i = 0; i < n1; ++i)
    for (size_t j = 0; j < n2; ++j) {
      const size_t q = i * n2 + j;
      xi << g1.x[i], g2.x[j];
      const bool edge = i == 0 || j == 0 || i + 1 == n1 || j + 1 == n2;
      if (su.safety) {
        const bool on_barrier = (i == 0 && g1.lo_barrier) || (i + 1 == n1 && g1.hi_barrier) ||
                                (j == 0 && g2.lo_barrier) || (j + 1 == n2 && g2.hi_barrier);
        const bool safe = !su.empty && !on_barrier && su.model.cost.barrier(xi) > 0.0;
        nd.g0[q] = safe ? 1.0 : 0.0;
        nd.fixed[q] = edge || !safe;
      } else {
        nd.c[q] = su.model.cost.running(xi);
        nd.g0[q] = std::exp(-su.model.cost.terminal(xi));
        nd.fixed[q] = edge;
      }
    }
  return nd;
}

// Shortley–Weller: a node next to a barrier piece that is not a grid line
// sees the barrier (F = 0) at its true distance along each axis instead of at
// the next node, which keeps the scheme second order there rather than first
// (staircase). The distance is floored at h/4: nearer nodes give very stiff
// rows that ring under Crank–Nicolson.
void shortley_weller(const ReducedModel& model, const FeatureGrid& g1, const FeatureGrid& g2, const NodeData& nd,
                     GridOperator& op) {
  const size_t n1 = g1.x.size(), n2 = g2.x.size();
  auto to_barrier = [&](Eigen::Vector2d from, Eigen::Vector2d dir, double h) {
    double a = 0.0, b = h;  // r(from + a dir) > 0 >= r(from + b dir)
    for (int it = 0; it < 60; ++it) {
      const double m = 0.5 * (a + b);
      (model.cost.barrier(from + m * dir) > 0.0 ? a : b) = m;
    }
    return std::max(0.5 * (a + b), 0.25 * h);
  };
  auto masked = [&](size_t q) { return nd.fixed[q] && nd.g0[q] == 0.0; };
  for (size_t i = 1; i + 1 < n1; ++i)
    for (size_t j = 1; j + 1 < n2; ++j) {
      const size_t q = i * n2 + j;
      if (nd.fixed[q]) continue;
      const Eigen::Vector2d x(g1.x[i], g2.x[j]);
      const bool lo1 = masked(q - n2) && i - 1 > 0, up1 = masked(q + n2) && i + 1 < n1 - 1;
      const bool lo2 = masked(q - 1) && j - 1 > 0, up2 = masked(q + 1) && j + 1 < n2 - 1;
      if (lo1 || up1) {
        double hm = g1.x[i] - g1.x[i - 1], hp = g1.x[i + 1] - g1.x[i];
        if (lo1) hm = to_barrier(x, Eigen::Vector2d(-1, 0), hm);
        if (up1) hp = to_barrier(x, Eigen::Vector2d(1, 0), hp);
        const auto& f = model.features[0];
        stencil(hm, hp, 0.5 * f.alpha(x[0]), f.drift(x[0]), &op.lo1[q], &op.di1[q], &op.up1[q]);
      }
      if (lo2 || up2) {
        double hm = g2.x[j] - g2.x[j - 1], hp = g2.x[j + 1] - g2.x[j];
        if (lo2) hm = to_barrier(x, Eigen::Vector2d(0, -1), hm);
        if (up2) hp = to_barrier(x, Eigen::Vector2d(0, 1), hp);
        const auto& f = model.features[1];
        stencil(hm, hp, 0.5 * f.alpha(x[1]), f.drift(x[1]), &op.lo2[q], &op.di2[q], &op.up2[q]);
      }
    }
}

// The sub-block [b0, b1) of grid x over the region's axis, plus the cubic
// stencil's reach.
void region_block(const std::vector<double>& x, const std::vector<double>& axis, size_t* b0, size_t* b1) {
  const double lo = *std::min_element(axis.begin(), axis.end()), hi = *std::max_element(axis.begin(), axis.end());
  size_t i0 = size_t(std::lower_bound(x.begin(), x.end(), lo) - x.begin());
  size_t i1 = size_t(std::upper_bound(x.begin(), x.end(), hi) - x.begin());
  *b0 = i0 >= 3 ? i0 - 3 : 0;
  *b1 = std::min(x.size(), i1 + 3);
}

// One 2-D grid (k = 2) by Douglas ADI.
std::unique_ptr<ExactSolution> solve_grid(const FdSetup& su, ReferenceSummary sum) {
  const auto& model = su.model;
  sum.method = ReferenceSolver::fd_2d_adi;
  sum.reason = su.separable ? "reference.fd_split is off: one 2-D grid"
                            : (su.safety ? "a barrier piece couples the features" : "the cost couples the features");
  FeatureGrid g1 = feature_grid(model.features[0], su.T, su.region[0], su.bounds[0], su.opt);
  FeatureGrid g2 = feature_grid(model.features[1], su.T, su.region[1], su.bounds[1], su.opt);
  const size_t n1 = g1.x.size(), n2 = g2.x.size();
  const NodeData nd = grid_nodes(su, g1, g2);
  // Keep the sub-block over the region (plus the cubic stencil's reach).
  size_t i0, i1, j0, j1;
  region_block(g1.x, su.region[0], &i0, &i1);
  region_block(g2.x, su.region[1], &j0, &j1);
  auto keep = [&](const std::vector<double>& u) {
    std::vector<double> s;
    s.reserve((i1 - i0) * (j1 - j0));
    for (size_t i = i0; i < i1; ++i)
      for (size_t j = j0; j < j1; ++j) s.push_back(u[i * n2 + j]);
    return s;
  };
  AxisOperator o1 = make_operator(model.features[0], g1.x), o2 = make_operator(model.features[1], g2.x);
  GridOperator op;
  for (auto* v : {&op.lo1, &op.di1, &op.up1, &op.lo2, &op.di2, &op.up2}) v->assign(n1 * n2, 0.0);
  for (size_t i = 0; i < n1; ++i)
    for (size_t j = 0; j < n2; ++j) {
      const size_t q = i * n2 + j;
      op.lo1[q] = o1.lo[i], op.di1[q] = o1.di[i], op.up1[q] = o1.up[i];
      op.lo2[q] = o2.lo[j], op.di2[q] = o2.di[j], op.up2[q] = o2.up[j];
    }
  if (su.safety) shortley_weller(model, g1, g2, nd, op);
  auto snaps = solve_2d(n1, n2, op, nd, su.steps, su.taus.size(), keep);
  sum.fd_points = {int(n1), int(n2)};
  sum.fd_domain = {{g1.x.front(), g1.x.back()}, {g2.x.front(), g2.x.back()}};
  sum.fd_min_spacing = {min_spacing(g1.x), min_spacing(g2.x)};
  std::vector<double> xs(g1.x.begin() + long(i0), g1.x.begin() + long(i1));
  std::vector<double> ys(g2.x.begin() + long(j0), g2.x.begin() + long(j1));
  auto sol = std::make_unique<GridFd>(model, su.T, su.taus, std::move(xs), std::move(ys), std::move(snaps));
  sol->set_summary(std::move(sum));
  return sol;
}

}  // namespace

std::unique_ptr<ExactSolution> solve_fd(const ReducedModel& model, double T,
                                        const std::vector<std::vector<double>>& region,
                                        const std::vector<double>& times, const ReferenceOptions& opt) {
  const int k = model.k();
  if (int(region.size()) != k)
    throw InputError("grid.xi: expected " + std::to_string(k) + " axes (one per feature), got " +
                     std::to_string(region.size()));
  FdSetup su{model, T, region, opt};
  su.safety = model.problem == ProblemKind::safety;
  const auto& spec = model.cost.spec();
  if (su.safety && spec.kind == systems::CostSpec::Kind::module && k != 1)
    throw InputError("cost.type: finite differences of a safety problem with a module barrier need k = 1, got k = " +
                     std::to_string(k));
  if (su.safety && spec.kind != systems::CostSpec::Kind::min_affine && spec.kind != systems::CostSpec::Kind::module)
    throw InputError("cost.type: a safety problem needs a min_affine barrier, got quadratic");
  su.bounds.resize(size_t(k));
  if (su.safety && spec.kind == systems::CostSpec::Kind::module)
    su.bounds = {module_barrier_bounds(model, region[0], &su.empty)};
  else if (su.safety)
    su.bounds = barrier_bounds(spec, k, &su.separable, &su.empty);
  else su.separable = spec.kind == systems::CostSpec::Kind::quadratic;

  su.taus = snapshot_horizons(model.problem, T, times);
  int full_steps = 0;
  su.steps = plan_steps(su.taus, opt.fd_dt, opt.fd_rannacher_steps, &full_steps);

  ReferenceSummary sum;
  sum.problem = model.problem;
  sum.T = T;
  sum.fd_steps = full_steps;
  for (size_t i = 1; i < su.taus.size(); ++i)
    sum.fd_dt = std::max(sum.fd_dt, (su.taus[i] - su.taus[i - 1]) /
                                        std::ceil((su.taus[i] - su.taus[i - 1]) / opt.fd_dt - 1e-9));
  sum.ode_check = std::numeric_limits<double>::quiet_NaN();

  if ((su.separable && opt.fd_split) || k == 1) return solve_product(su, std::move(sum));
  if (k != 2)
    throw InputError("reference.method: finite differences solve coupled problems with k <= 2 features, got k = " +
                     std::to_string(k));
  return solve_grid(su, std::move(sum));
}

}  // namespace pirl::reference
