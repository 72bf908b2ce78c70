#include "reduction/reduced_model.hpp"

#include <algorithm>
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

namespace {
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
