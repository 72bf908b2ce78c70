#include "control/dynamics.hpp"

#include "control/controllers.hpp"

namespace pirl::control {

BatchDynamics::BatchDynamics(const systems::Sde& sde, const systems::FeatureMap& features,
                             const systems::FeatureCost& cost)
    : sde_(sde),
      features_(features),
      cost_(cost),
      n_(sde.dim()),
      m_(sde.noise_dim()),
      k_(features.output_dim()) {
  if (sde.is_linear()) A_ = &sde.A().csr();
  if (const auto* W = features.linear_weights()) {
    W_ = Eigen::MatrixXd(*W);
    linear_features_ = true;
  }
}

Eigen::MatrixXd BatchDynamics::features(const Eigen::Ref<const Eigen::MatrixXd>& X) const {
  if (linear_features_) return W_ * X;  // dense k×n times n×B
  Eigen::MatrixXd XI(k_, X.cols());
  if (sde_.has_module() || cost_.module_running()) {  // one batched call (columns of X: rows of B×n)
    const Eigen::MatrixXd Xc = X;
    features_.value_rows(Xc.data(), Xc.cols(), XI.data());
    return XI;
  }
  for (Eigen::Index b = 0; b < X.cols(); ++b) XI.col(b) = features_.value(X.col(b));
  return XI;
}

void BatchDynamics::step(Eigen::MatrixXd& X, const Eigen::MatrixXd* U, const Eigen::Ref<const Eigen::MatrixXd>& dW,
                         double dt, Workspace& ws) const {
  if (sde_.has_module()) {
    // A problem module's f or σ(x): the columns of X are the rows of a B×n
    // batch; X ← X + f(X) dt + σ(X)(U dt + dW) in one call of each.
    if (U) {
      ws.noise.noalias() = dt * (*U) + dW;
    } else {
      ws.noise = dW;
    }
    ws.drift.resize(X.rows(), X.cols());
    sde_.euler_rows(X.data(), ws.noise.data(), X.cols(), dt, ws.drift.data(), 1.0);
    X.swap(ws.drift);
    return;
  }
  if (A_) {
    ws.drift.resize(X.rows(), X.cols());
    const int* rp = A_->outerIndexPtr();
    const int* ci = A_->innerIndexPtr();
    const double* av = A_->valuePtr();
    // Four states at a time: independent accumulators hide the add latency.
    Eigen::Index b = 0;
    for (; b + 4 <= X.cols(); b += 4) {
      const double *x0 = X.col(b).data(), *x1 = X.col(b + 1).data(), *x2 = X.col(b + 2).data(),
                   *x3 = X.col(b + 3).data();
      double *d0 = ws.drift.col(b).data(), *d1 = ws.drift.col(b + 1).data(), *d2 = ws.drift.col(b + 2).data(),
             *d3 = ws.drift.col(b + 3).data();
      for (int i = 0; i < n_; ++i) {
        double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
        for (int e = rp[i]; e < rp[i + 1]; ++e) {
          const double v = av[e];
          const int j = ci[e];
          a0 += v * x0[j];
          a1 += v * x1[j];
          a2 += v * x2[j];
          a3 += v * x3[j];
        }
        d0[i] = a0, d1[i] = a1, d2[i] = a2, d3[i] = a3;
      }
    }
    for (; b < X.cols(); ++b) {
      const double* x = X.col(b).data();
      double* d = ws.drift.col(b).data();
      for (int i = 0; i < n_; ++i) {
        double acc = 0.0;
        for (int e = rp[i]; e < rp[i + 1]; ++e) acc += av[e] * x[ci[e]];
        d[i] = acc;
      }
    }
  } else
    ws.drift = -sde_.theta() * X.array().cube().matrix();
  X += dt * ws.drift;
  const auto& sig = sde_.sigma();
  if (U) {
    ws.noise.noalias() = dt * (*U) + dW;
  } else {
    ws.noise = dW;
  }
  if (sig.kind() == systems::DiffusionSpec::Kind::dense)
    X.noalias() += sig.matrix() * ws.noise;
  else
    X.array() += ws.noise.array().colwise() * sig.diagonal().array();
}

Eigen::VectorXd BatchDynamics::running(const Eigen::Ref<const Eigen::MatrixXd>& XI) const {
  if (cost_.is_quadratic()) return (XI.array().square().matrix().transpose() * cost_.spec().weights);
  if (cost_.module_running()) {
    const Eigen::MatrixXd lanes = XI.transpose();  // feature-major: the lanes layout
    Eigen::VectorXd r(XI.cols());
    cost_.running_lanes(lanes.data(), int(XI.cols()), r.data());
    return r;
  }
  Eigen::VectorXd r(XI.cols());
  for (Eigen::Index b = 0; b < XI.cols(); ++b) r[b] = cost_.running(XI.col(b));
  return r;
}

Eigen::VectorXd BatchDynamics::terminal(const Eigen::Ref<const Eigen::MatrixXd>& XI) const {
  if (cost_.is_quadratic()) return (XI.array().square().matrix().transpose() * cost_.spec().terminal_weights);
  if (cost_.module_terminal()) {
    const Eigen::MatrixXd lanes = XI.transpose();
    Eigen::VectorXd r(XI.cols());
    cost_.terminal_lanes(lanes.data(), int(XI.cols()), r.data());
    return r;
  }
  Eigen::VectorXd r(XI.cols());
  for (Eigen::Index b = 0; b < XI.cols(); ++b) r[b] = cost_.terminal(XI.col(b));
  return r;
}

}  // namespace pirl::control
