#include "reduction/reduced_model.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace pirl::reduction {

Fit1D Fit1D::constant_fit(double v) {
  Fit1D f;
  f.kind = Kind::constant;
  f.value = v;
  return f;
}

Fit1D Fit1D::affine_fit(double slope, double intercept) {
  Fit1D f;
  f.kind = Kind::affine;
  f.slope = slope;
  f.intercept = intercept;
  return f;
}

std::vector<double> Fit1D::chebyshev_nodes(double lo, double hi, int N) {
  std::vector<double> x(static_cast<size_t>(N));
  const double c = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
  for (int j = 0; j < N; ++j) x[size_t(j)] = c + h * std::cos(M_PI * (2.0 * j + 1.0) / (2.0 * N));
  return x;
}

Fit1D Fit1D::chebyshev_fit(double lo, double hi, const std::vector<double>& y) {
  // c_m = (2 − δ_m0)/N Σ_j y_j cos(m (2j+1)π/(2N)): the discrete orthogonality of T_m at the nodes.
  const int N = int(y.size());
  Fit1D f;
  f.kind = Kind::chebyshev;
  f.grid = {lo, hi};
  f.values.assign(size_t(N), 0.0);
  for (int m = 0; m < N; ++m) {
    double s = 0.0;
    for (int j = 0; j < N; ++j) s += y[size_t(j)] * std::cos(M_PI * m * (2.0 * j + 1.0) / (2.0 * N));
    f.values[size_t(m)] = (m == 0 ? 1.0 : 2.0) * s / N;
  }
  return f;
}

namespace {
// Σ c_m T_m(u) and its u-derivative Σ c_m T_m'(u), by Clenshaw for both.
void chebyshev_eval(const std::vector<double>& c, double u, double* value, double* du) {
  double b1 = 0.0, b2 = 0.0, d1 = 0.0, d2 = 0.0;
  for (size_t m = c.size(); m-- > 1;) {
    const double b0 = 2.0 * u * b1 - b2 + c[m];
    const double dd = 2.0 * u * d1 - d2 + 2.0 * b1;
    b2 = b1;
    b1 = b0;
    d2 = d1;
    d1 = dd;
  }
  *value = u * b1 - b2 + c[0];
  *du = u * d1 - d2 + b1;
}

double chebyshev_at(const Fit1D& f, double xi, bool derivative) {
  const double lo = f.grid[0], hi = f.grid[1], half = 0.5 * (hi - lo);
  const double x = std::min(std::max(xi, lo), hi);
  double v, du;
  chebyshev_eval(f.values, (x - 0.5 * (lo + hi)) / half, &v, &du);
  const double slope = du / half;
  return derivative ? slope : v + slope * (xi - x);
}

// Index of the table segment [g_i, g_{i+1}] used for xi (clamped at the ends).
size_t segment(const std::vector<double>& g, double xi) {
  if (g.size() < 2) return 0;
  auto it = std::upper_bound(g.begin(), g.end(), xi);
  size_t i = size_t(std::max<std::ptrdiff_t>(0, (it - g.begin()) - 1));
  return std::min(i, g.size() - 2);
}
}  // namespace

double Fit1D::operator()(double xi) const {
  switch (kind) {
    case Kind::constant:
      return value;
    case Kind::affine:
      return slope * xi + intercept;
    case Kind::table: {
      if (grid.size() == 1) return values[0];
      size_t i = segment(grid, xi);
      double w = (xi - grid[i]) / (grid[i + 1] - grid[i]);
      return values[i] + w * (values[i + 1] - values[i]);
    }
    case Kind::chebyshev:
      return chebyshev_at(*this, xi, false);
  }
  return 0.0;
}

double Fit1D::derivative(double xi) const {
  switch (kind) {
    case Kind::constant:
      return 0.0;
    case Kind::affine:
      return slope;
    case Kind::table: {
      if (grid.size() == 1) return 0.0;
      size_t i = segment(grid, xi);
      return (values[i + 1] - values[i]) / (grid[i + 1] - grid[i]);
    }
    case Kind::chebyshev:
      return chebyshev_at(*this, xi, true);
  }
  return 0.0;
}

std::string Fit1D::describe() const {
  std::ostringstream s;
  switch (kind) {
    case Kind::constant:
      s << "constant " << value;
      break;
    case Kind::affine:
      s << "affine " << slope << "*xi + " << intercept;
      break;
    case Kind::table:
      s << "table (" << grid.size() << " points)";
      break;
    case Kind::chebyshev:
      s << "chebyshev (" << values.size() << " terms on [" << grid[0] << ", " << grid[1] << "])";
      break;
  }
  return s.str();
}

bool ReducedModel::is_linear() const {
  for (const auto& f : features)
    if (f.alpha.kind != Fit1D::Kind::constant ||
        (f.drift.kind != Fit1D::Kind::affine && f.drift.kind != Fit1D::Kind::constant))
      return false;
  return true;
}

const char* to_string(ProblemKind k) { return k == ProblemKind::value ? "value" : "safety"; }

}  // namespace pirl::reduction
