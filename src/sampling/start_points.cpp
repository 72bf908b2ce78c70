#include "sampling/start_points.hpp"

#include <cmath>
#include <sstream>

#include "core/error.hpp"

namespace pirl::sampling {

std::vector<Eigen::VectorXd> tensor_grid(const std::vector<std::vector<double>>& axes) {
  std::vector<Eigen::VectorXd> out;
  if (axes.empty()) return out;
  const int k = int(axes.size());
  size_t total = 1;
  for (const auto& a : axes) total *= a.size();
  out.reserve(total);
  std::vector<size_t> idx(size_t(k), 0);
  for (size_t c = 0; c < total; ++c) {
    Eigen::VectorXd v(k);
    for (int i = 0; i < k; ++i) v[i] = axes[size_t(i)][idx[size_t(i)]];
    out.push_back(v);
    for (int i = k - 1; i >= 0; --i) {  // last axis fastest
      if (++idx[size_t(i)] < axes[size_t(i)].size()) break;
      idx[size_t(i)] = 0;
    }
  }
  return out;
}

void check_feature_range(const systems::FeatureMap& features, const std::vector<Eigen::VectorXd>& xi,
                         const std::string& where) {
  for (size_t s = 0; s < xi.size(); ++s) {
    if (xi[s].size() != features.output_dim()) {
      throw_input(where + "[" + std::to_string(s) + "]", "expected " + std::to_string(features.output_dim()) +
                                                             " features, got " + std::to_string(xi[s].size()));
    }
    for (int i = 0; i < xi[s].size(); ++i) {
      auto [lo, hi] = features.range(i);
      const double v = xi[s][i];
      // Squared norms reach 0 only at x = 0 on the whole range; a start there
      // is degenerate but legal, so the range is closed.
      if (!(v >= lo && v <= hi)) {
        std::ostringstream m;
        m << "feature " << i + 1 << " value " << v << " is outside the feature's range [" << lo << ", " << hi << "]";
        throw_input(where + "[" + std::to_string(i) + "]", m.str());
      }
    }
  }
}

namespace {

// Gauss–Newton onto {p(x) = ξ} with a central-difference Jacobian (k small).
Eigen::VectorXd project(const systems::FeatureMap& f, Eigen::VectorXd x, const Eigen::VectorXd& xi) {
  const int n = int(x.size()), k = int(xi.size());
  for (int it = 0; it < 50; ++it) {
    Eigen::VectorXd r = xi - f.value(x);
    if (r.norm() <= 1e-12 * (1.0 + xi.norm())) return x;
    Eigen::MatrixXd J(k, n);
    for (int j = 0; j < n; ++j) {
      const double h = 1e-6 * (1.0 + std::abs(x[j]));
      Eigen::VectorXd xp = x, xm = x;
      xp[j] += h;
      xm[j] -= h;
      J.col(j) = (f.value(xp) - f.value(xm)) / (2 * h);
    }
    Eigen::MatrixXd G = J * J.transpose();
    x += J.transpose() * G.ldlt().solve(r);
  }
  return x;
}

}  // namespace

std::vector<Eigen::VectorXd> lift_starts(const systems::FeatureMap& features,
                                         const std::vector<Eigen::VectorXd>& xi, Lift lift,
                                         const Eigen::VectorXd& lift_state) {
  const int n = features.input_dim();
  if (lift == Lift::state && lift_state.size() != n)
    throw_input("simulate.lift_state", "expected " + std::to_string(n) + " entries, got " +
                                           std::to_string(lift_state.size()));
  std::vector<Eigen::VectorXd> out;
  out.reserve(xi.size());
  for (size_t s = 0; s < xi.size(); ++s) {
    Eigen::VectorXd x;
    if (lift == Lift::min_norm) {
      x = features.lift(xi[s]);
    } else if (features.linear_weights()) {
      // x₀ + Wᵀ(WWᵀ)⁻¹(ξ − Wx₀): the min-norm lift is exactly Wᵀ(WWᵀ)⁻¹.
      x = lift_state + features.lift(xi[s] - features.value(lift_state));
    } else {
      x = project(features, lift_state, xi[s]);
    }
    const double err = (features.value(x) - xi[s]).norm();
    if (!(err <= 1e-8 * (1.0 + xi[s].norm()))) {
      std::ostringstream m;
      m << "simulate.lift: the lifted state of start " << s << " misses its level set by " << err;
      throw RuntimeFailure(m.str());
    }
    out.push_back(std::move(x));
  }
  return out;
}

}  // namespace pirl::sampling
