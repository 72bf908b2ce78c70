#include "reference/riccati.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>

#include "core/error.hpp"

namespace pirl::reference {

Eigen::VectorXd integrate_rk45(const std::function<Eigen::VectorXd(double, const Eigen::VectorXd&)>& f,
                               double s0, double s1, Eigen::VectorXd y, const OdeOptions& opt,
                               OdeSummary* summary) {
  // Dormand–Prince 5(4) tableau, first-same-as-last.
  constexpr double c2 = 1.0 / 5, c3 = 3.0 / 10, c4 = 4.0 / 5, c5 = 8.0 / 9;
  constexpr double a21 = 1.0 / 5;
  constexpr double a31 = 3.0 / 40, a32 = 9.0 / 40;
  constexpr double a41 = 44.0 / 45, a42 = -56.0 / 15, a43 = 32.0 / 9;
  constexpr double a51 = 19372.0 / 6561, a52 = -25360.0 / 2187, a53 = 64448.0 / 6561, a54 = -212.0 / 729;
  constexpr double a61 = 9017.0 / 3168, a62 = -355.0 / 33, a63 = 46732.0 / 5247, a64 = 49.0 / 176,
                   a65 = -5103.0 / 18656;
  constexpr double b1 = 35.0 / 384, b3 = 500.0 / 1113, b4 = 125.0 / 192, b5 = -2187.0 / 6784, b6 = 11.0 / 84;
  constexpr double e1 = 71.0 / 57600, e3 = -71.0 / 16695, e4 = 71.0 / 1920, e5 = -17253.0 / 339200,
                   e6 = 22.0 / 525, e7 = -1.0 / 40;
  OdeSummary local;
  if (s1 <= s0) return y;
  double s = s0;
  double h = std::min(s1 - s0, 1e-3 * std::max(1.0, s1 - s0));
  Eigen::VectorXd k1 = f(s, y);
  while (s < s1) {
    if (local.steps + local.rejected >= opt.max_steps)
      throw RuntimeFailure("RK45: more than " + std::to_string(opt.max_steps) + " steps");
    const bool last = s + h >= s1 * (1 - 1e-15) - 1e-300;
    if (last) h = s1 - s;
    Eigen::VectorXd k2 = f(s + c2 * h, y + h * a21 * k1);
    Eigen::VectorXd k3 = f(s + c3 * h, y + h * (a31 * k1 + a32 * k2));
    Eigen::VectorXd k4 = f(s + c4 * h, y + h * (a41 * k1 + a42 * k2 + a43 * k3));
    Eigen::VectorXd k5 = f(s + c5 * h, y + h * (a51 * k1 + a52 * k2 + a53 * k3 + a54 * k4));
    Eigen::VectorXd k6 = f(s + h, y + h * (a61 * k1 + a62 * k2 + a63 * k3 + a64 * k4 + a65 * k5));
    Eigen::VectorXd y_new = y + h * (b1 * k1 + b3 * k3 + b4 * k4 + b5 * k5 + b6 * k6);
    Eigen::VectorXd k7 = f(s + h, y_new);
    Eigen::VectorXd e = h * (e1 * k1 + e3 * k3 + e4 * k4 + e5 * k5 + e6 * k6 + e7 * k7);
    double err = 0.0;
    for (Eigen::Index i = 0; i < y.size(); ++i) {
      double scale = opt.atol + opt.rtol * std::max(std::abs(y[i]), std::abs(y_new[i]));
      err = std::max(err, std::abs(e[i]) / scale);
    }
    if (!std::isfinite(err)) throw RuntimeFailure("RK45: non-finite state at s = " + std::to_string(s));
    if (err <= 1.0) {
      s = last ? s1 : s + h;
      y = std::move(y_new);
      k1 = std::move(k7);
      ++local.steps;
    } else {
      ++local.rejected;
    }
    double factor = err == 0.0 ? 5.0 : std::clamp(0.9 * std::pow(err, -0.2), 0.2, 5.0);
    h *= factor;
    if (h < 1e-14 * std::max(1.0, std::abs(s)))
      throw RuntimeFailure("RK45: step size underflow at s = " + std::to_string(s));
  }
  if (summary) *summary = local;
  return y;
}

ScalarRiccati::ScalarRiccati(double a, double alpha, double r2, double rT)
    : a_(a), alpha_(alpha), r2_(r2), rT_(rT) {}

ScalarRiccati::State ScalarRiccati::at_horizon(double tau) const {
  const double PT = 2.0 * rT_;
  const double gamma = std::sqrt(std::max(0.0, a_ * a_ + 2.0 * alpha_ * r2_));
  const double x = gamma * tau;
  // s = tanh(γτ)/γ, continuous at γ = 0 (where it is τ).
  const double s = x < 1e-4 ? tau * (1.0 - x * x / 3.0 + 2.0 * x * x * x * x / 15.0) : std::tanh(x) / gamma;
  const double log_cosh = x + std::log1p(std::exp(-2.0 * x)) - std::log(2.0);
  State st;
  st.P = (PT + (a_ * PT + 2.0 * r2_) * s) / (1.0 + (alpha_ * PT - a_) * s);
  st.q = 0.5 * (a_ * tau + log_cosh + std::log1p((alpha_ * PT - a_) * s));
  return st;
}

ScalarRiccati::State ScalarRiccati::integrate(double tau, const OdeOptions& opt) const {
  auto rhs = [this](double, const Eigen::VectorXd& y) {
    Eigen::VectorXd d(2);
    d[0] = 2.0 * r2_ + 2.0 * a_ * y[0] - alpha_ * y[0] * y[0];
    d[1] = 0.5 * alpha_ * y[0];
    return d;
  };
  Eigen::VectorXd y0(2);
  y0 << 2.0 * rT_, 0.0;
  Eigen::VectorXd y = integrate_rk45(rhs, 0.0, tau, y0, opt);
  return {y[0], y[1]};
}

double ScalarRiccati::cost_to_go(double xi, double tau) const {
  State s = at_horizon(tau);
  return 0.5 * s.P * xi * xi + s.q;
}

double ScalarRiccati::control(double xi, double tau) const {
  return -std::sqrt(alpha_) * at_horizon(tau).P * xi;
}

MatrixRiccati::MatrixRiccati(Eigen::MatrixXd A, Eigen::MatrixXd sigma, Eigen::MatrixXd Q, Eigen::MatrixXd QT,
                             const OdeOptions& opt)
    : A_(std::move(A)), S_(sigma * sigma.transpose()), Q_(std::move(Q)), QT_(std::move(QT)), opt_(opt) {}

std::vector<MatrixRiccati::State> MatrixRiccati::at_horizons(const std::vector<double>& taus) const {
  const Eigen::Index n = A_.rows();
  auto rhs = [&](double, const Eigen::VectorXd& y) {
    Eigen::Map<const Eigen::MatrixXd> P(y.data(), n, n);
    Eigen::VectorXd d(n * n + 1);
    Eigen::Map<Eigen::MatrixXd> dP(d.data(), n, n);
    Eigen::MatrixXd SP = S_ * P;
    dP = 2.0 * Q_ + A_.transpose() * P + P * A_ - P * SP;
    d[n * n] = 0.5 * SP.trace();
    return d;
  };
  std::vector<size_t> order(taus.size());
  std::iota(order.begin(), order.end(), size_t(0));
  std::sort(order.begin(), order.end(), [&](size_t i, size_t j) { return taus[i] < taus[j]; });
  Eigen::VectorXd y(n * n + 1);
  Eigen::Map<Eigen::MatrixXd>(y.data(), n, n) = 2.0 * QT_;
  y[n * n] = 0.0;
  double s = 0.0;
  std::vector<State> out(taus.size());
  for (size_t idx : order) {
    y = integrate_rk45(rhs, s, taus[idx], y, opt_);
    s = std::max(s, taus[idx]);
    Eigen::MatrixXd P = Eigen::Map<const Eigen::MatrixXd>(y.data(), n, n);
    out[idx].P = 0.5 * (P + P.transpose());
    out[idx].q = y[n * n];
  }
  return out;
}

Eigen::MatrixXd feature_quadratic(const Eigen::Ref<const Eigen::MatrixXd>& W,
                                  const Eigen::Ref<const Eigen::VectorXd>& w) {
  return W.transpose() * w.asDiagonal() * W;
}

ReducedRiccati::ReducedRiccati(const reduction::ReducedModel& model, double T,
                               const std::vector<double>& check_times, const ReferenceOptions& opt)
    : T_(T) {
  std::string why;
  if (!riccati_applies(model, &why)) throw InputError("reference.method: riccati does not apply: " + why);
  const auto& spec = model.cost.spec();
  for (int i = 0; i < model.k(); ++i) {
    const auto& f = model.features[size_t(i)];
    double a = f.drift.kind == reduction::Fit1D::Kind::affine ? f.drift.slope : 0.0;
    features_.emplace_back(a, f.alpha.value, spec.weights[i], spec.terminal_weights[i]);
  }
  summary_.method = ReferenceSolver::riccati;
  summary_.problem = model.problem;
  summary_.T = T;
  OdeOptions ode;
  ode.rtol = ode.atol = opt.riccati_tol;
  double check = 0.0;
  for (double t : check_times) {
    double tau = T - t;
    if (tau < 0) continue;
    for (const auto& r : features_) {
      auto c = r.at_horizon(tau);
      auto o = r.integrate(tau, ode);
      check = std::max({check, std::abs(c.P - o.P), std::abs(c.q - o.q)});
    }
  }
  summary_.ode_check = check_times.empty() ? std::numeric_limits<double>::quiet_NaN() : check;
}

double ReducedRiccati::cost_to_go(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const {
  double v = 0.0;
  for (size_t i = 0; i < features_.size(); ++i) v += features_[i].cost_to_go(xi[Eigen::Index(i)], T_ - t);
  return v;
}

double ReducedRiccati::value(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const {
  return std::exp(-cost_to_go(xi, t));
}

Eigen::VectorXd ReducedRiccati::control(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const {
  Eigen::VectorXd u(xi.size());
  for (size_t i = 0; i < features_.size(); ++i)
    u[Eigen::Index(i)] = features_[i].control(xi[Eigen::Index(i)], T_ - t);
  return u;
}

}  // namespace pirl::reference
