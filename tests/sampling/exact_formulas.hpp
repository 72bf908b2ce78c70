// Closed forms used as references by the sampling tests (reference/NOTES.md).
#pragma once
#include <cmath>

namespace pirl::test {

// V_i(ξ, τ) of dξ = aξ dt + √α(u dt + dB), running cost r2 ξ², terminal rT ξ².
inline double scalar_lq_value(double a, double alpha, double r2, double rT, double xi, double tau) {
  const double PT = 2 * rT, g = std::sqrt(a * a + 2 * alpha * r2);
  const double ch = std::cosh(g * tau), sh = std::sinh(g * tau);
  const double P = (g * PT * ch + (a * PT + 2 * r2) * sh) / (g * ch + (alpha * PT - a) * sh);
  const double B = (alpha * PT - a) / g;
  const double q = 0.5 * (a * tau + std::log(ch + B * sh));
  return 0.5 * P * xi * xi + q;
}

// P(dξ = √α dB started at ξ0 stays below b up to t) (zero drift).
inline double survival_below_zero_drift(double alpha, double b, double xi0, double t) {
  if (xi0 >= b) return 0.0;
  if (t <= 0) return 1.0;
  return std::erf((b - xi0) / std::sqrt(2 * alpha * t));
}

// P(dξ = aξ dt + √α dB started at ξ0 > 0 stays above the equilibrium 0).
inline double survival_above_equilibrium(double a, double alpha, double xi0, double t) {
  if (t <= 0) return xi0 > 0 ? 1.0 : 0.0;
  const double v = alpha * (1 - std::exp(-2 * a * t)) / (2 * a);
  return std::erf(xi0 / std::sqrt(2 * v));
}

}  // namespace pirl::test
