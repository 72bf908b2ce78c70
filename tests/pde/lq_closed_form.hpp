// Closed-form solutions used as exact references by the PDE and training
// tests (NOTES.md, "Exact formulas"): the scalar Riccati value function of
//   dξ = aξ dt + √α(u dt + dB),  running cost r₂ξ², terminal r_Tξ², control ½u²,
// so φ = E exp(−∫r − r_T) = exp(−½P(τ)ξ² − q(τ)), τ = T − t; several
// independent features multiply. Templated on the scalar so that the same
// formulas give doubles and differentiable torch tensors.
#pragma once
#include <cmath>
#include <vector>

namespace pirl::test {

struct ScalarLq {
  double a = 1.0;      // drift slope: α β(ξ) = a ξ
  double alpha = 1.0;  // diffusion α
  double r2 = 0.5;     // running cost weight
  double rT = 0.5;     // terminal cost weight
};

// V = ½P(τ)ξ² + q(τ) for one feature. X, Tau: double or torch::Tensor.
template <class X, class Tau>
auto lq_value_v(const ScalarLq& s, const X& xi, const Tau& tau) {
  using std::cosh;
  using std::log;
  using std::sinh;
  const double g = std::sqrt(s.a * s.a + 2.0 * s.alpha * s.r2);
  const double PT = 2.0 * s.rT;
  const double B = (s.alpha * PT - s.a) / g;
  auto c = cosh(g * tau), sh = sinh(g * tau);
  auto P = (g * PT * c + (s.a * PT + 2.0 * s.r2) * sh) / (g * c + (s.alpha * PT - s.a) * sh);
  auto q = 0.5 * (s.a * tau + log(c + B * sh));
  return 0.5 * P * xi * xi + q;
}

// φ(ξ, t) for independent features.
inline double lq_phi(const std::vector<ScalarLq>& f, const std::vector<double>& xi, double t, double T) {
  double v = 0.0;
  for (size_t i = 0; i < f.size(); ++i) v += lq_value_v(f[i], xi[i], T - t);
  return std::exp(-v);
}

// E exp(−2S): the same problem with doubled costs; gives the Monte Carlo
// variance of exp(−S) exactly: Var = φ₂ − φ².
inline double lq_phi_second_moment(std::vector<ScalarLq> f, const std::vector<double>& xi, double t, double T) {
  for (auto& s : f) s.r2 *= 2.0, s.rT *= 2.0;
  return lq_phi(f, xi, t, T);
}

// Survival of dξ = aξ dt + √α dB below the barrier b up to horizon t, on
// (−∞, b], by Crank–Nicolson with a Rannacher start (NOTES.md), on a grid
// [lo, b] with F(lo) = 1 far away. Returns F on `grid` at each time of `times`.
struct Survival1D {
  std::vector<double> x;                 // grid
  std::vector<std::vector<double>> F;    // F[time index][grid index]
  double at(size_t ti, double xi) const {
    size_t i = 0;
    while (i + 2 < x.size() && x[i + 1] < xi) ++i;
    double w = (xi - x[i]) / (x[i + 1] - x[i]);
    return F[ti][i] + w * (F[ti][i + 1] - F[ti][i]);
  }
};

inline Survival1D survival_fd(double a, double alpha, double b, double lo, int n, double dt,
                              const std::vector<double>& times) {
  Survival1D s;
  const double h = (b - lo) / (n - 1);
  for (int i = 0; i < n; ++i) s.x.push_back(lo + i * h);
  std::vector<double> F(size_t(n), 1.0);
  F[size_t(n - 1)] = 0.0;
  double t = 0.0;
  int step = 0;
  size_t next = 0;
  auto solve = [&](double theta) {
    // (I − θ dt L) F_new = (I + (1−θ) dt L) F_old, L = aξ ∂ + ½α ∂², Dirichlet ends.
    const size_t nn = static_cast<size_t>(n);
    std::vector<double> A(nn), Bd(nn), C(nn), r(nn);
    for (int i = 1; i < n - 1; ++i) {
      double xi = s.x[size_t(i)];
      double lm = 0.5 * alpha / (h * h) - a * xi / (2 * h), lp = 0.5 * alpha / (h * h) + a * xi / (2 * h),
             l0 = -alpha / (h * h);
      r[size_t(i)] = F[size_t(i)] + (1 - theta) * dt * (lm * F[size_t(i - 1)] + l0 * F[size_t(i)] + lp * F[size_t(i + 1)]);
      A[size_t(i)] = -theta * dt * lm;
      Bd[size_t(i)] = 1 - theta * dt * l0;
      C[size_t(i)] = -theta * dt * lp;
    }
    Bd[0] = 1, C[0] = 0, r[0] = 1.0;
    A[size_t(n - 1)] = 0, Bd[size_t(n - 1)] = 1, r[size_t(n - 1)] = 0.0;
    for (int i = 1; i < n; ++i) {  // Thomas algorithm
      double m = A[size_t(i)] / Bd[size_t(i - 1)];
      Bd[size_t(i)] -= m * C[size_t(i - 1)];
      r[size_t(i)] -= m * r[size_t(i - 1)];
    }
    F[size_t(n - 1)] = r[size_t(n - 1)] / Bd[size_t(n - 1)];
    for (int i = n - 2; i >= 0; --i) F[size_t(i)] = (r[size_t(i)] - C[size_t(i)] * F[size_t(i + 1)]) / Bd[size_t(i)];
  };
  while (next < times.size()) {
    if (times[next] <= t + 1e-9) {
      s.F.push_back(F);
      ++next;
      continue;
    }
    solve(step < 4 ? 1.0 : 0.5);
    ++step;
    t = step * dt;
  }
  return s;
}

}  // namespace pirl::test
