#include "control/controllers.hpp"

#include <cmath>
#include <sstream>

#include <torch/torch.h>

#include "core/device.hpp"
#include "core/error.hpp"

namespace pirl::control {

namespace {

// The B×n tensor of the columns of an n×B matrix, created on `device` (the
// value model's: the run's).
torch::Tensor rows_tensor(const Eigen::Ref<const Eigen::MatrixXd>& M, c10::Device device = c10::kCPU) {
  return matrix_to_tensor(M.transpose(), torch::TensorOptions().dtype(torch::kFloat64).device(device));
}

Eigen::MatrixXd columns_matrix(const torch::Tensor& T) {
  auto c = T.to(torch::kCPU, torch::kFloat64).contiguous();
  return Eigen::Map<const Eigen::MatrixXd>(c.data_ptr<double>(), c.size(1), c.size(0));
}

void check_finite(const Eigen::MatrixXd& G, const ValueModel& v, double t) {
  if (G.allFinite()) return;
  std::ostringstream s;
  s << "control: non-finite value gradient at t = " << t << " from " << v.describe();
  if (!v.log_space()) s << "; the model has no neg_log method, so V = -log phi fails where phi underflows";
  throw RuntimeFailure(s.str());
}

}  // namespace

Eigen::MatrixXd apply_sigma(const systems::Diffusion& sigma, const Eigen::Ref<const Eigen::MatrixXd>& V) {
  if (sigma.kind() == systems::DiffusionSpec::Kind::dense) return sigma.matrix() * V;
  return sigma.diagonal().asDiagonal() * V;
}

Eigen::MatrixXd apply_sigma_transpose(const systems::Diffusion& sigma, const Eigen::Ref<const Eigen::MatrixXd>& G) {
  if (sigma.kind() == systems::DiffusionSpec::Kind::dense) return sigma.matrix().transpose() * G;
  return sigma.diagonal().asDiagonal() * G;
}

Eigen::MatrixXd apply_sigma_transpose(const systems::Diffusion& sigma, const Eigen::Ref<const Eigen::MatrixXd>& X,
                                      const Eigen::Ref<const Eigen::MatrixXd>& G) {
  if (!sigma.state_dependent()) return apply_sigma_transpose(sigma, G);
  // σ(x_b)ᵀ g_b for every column b, σ(X) in one call of the problem module.
  torch::NoGradGuard ng;
  const int64_t B = X.cols(), n = X.rows(), m = sigma.cols();
  const torch::Tensor S = sigma.at(rows_tensor(X)).to(torch::kCPU, torch::kFloat64).contiguous();
  const torch::Tensor g = rows_tensor(G);  // B×n
  const torch::Tensor u = sigma.diagonal_form() ? S * g : torch::bmm(S.transpose(1, 2), g.unsqueeze(2)).squeeze(2);
  (void)n;
  return columns_matrix(u.reshape({B, m}));
}

Eigen::MatrixXd feature_values(const systems::FeatureMap& features, const Eigen::Ref<const Eigen::MatrixXd>& X) {
  if (const auto* W = features.linear_weights()) return Eigen::MatrixXd(*W * X);
  torch::NoGradGuard ng;
  return columns_matrix(features.forward(rows_tensor(X)));
}

Eigen::MatrixXd feature_jacobian(const systems::FeatureMap& features, const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (const auto* W = features.linear_weights()) return Eigen::MatrixXd(*W);
  torch::AutoGradMode grad(true);
  auto X = rows_tensor(x).requires_grad_(true);  // 1×n
  auto P = features.forward(X);                  // 1×k
  const int k = features.output_dim();
  Eigen::MatrixXd J(k, x.size());
  for (int i = 0; i < k; ++i) {
    auto g = torch::autograd::grad({P.select(1, i).sum()}, {X}, {}, /*retain_graph=*/true)[0];
    J.row(i) = columns_matrix(g).col(0).transpose();
  }
  return J;
}

// ---------------------------------------------------------------- value gradient

ValueGradientController::ValueGradientController(std::string name, std::shared_ptr<const ValueModel> value,
                                                 const systems::FeatureMap& features,
                                                 const systems::Diffusion& sigma)
    : name_(std::move(name)), value_(std::move(value)), features_(features), sigma_(sigma) {
  if (const auto* W = features_.linear_weights()) {
    linear_ = true;
    W_ = Eigen::MatrixXd(*W);
    Wt_ = W_.transpose();
  }
  if (value_->k() != features_.output_dim())
    throw InputError("control: the value model takes k = " + std::to_string(value_->k()) +
                     " features, the feature map gives " + std::to_string(features_.output_dim()));
}

Eigen::MatrixXd ValueGradientController::gradient(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const {
  torch::AutoGradMode grad(true);
  Eigen::MatrixXd G;
  if (linear_) {
    // Chain rule by hand: ∇ₓV = Wᵀ∇_ξV, so autograd only sees the k inputs.
    Eigen::MatrixXd XI = W_ * X;
    auto xi = rows_tensor(XI, value_->device()).requires_grad_(true);
    auto V = value_->cost_to_go(xi, t);
    auto g = torch::autograd::grad({V.sum()}, {xi})[0];
    G = Wt_ * columns_matrix(g);
  } else {
    auto x = rows_tensor(X, value_->device()).requires_grad_(true);
    auto V = value_->cost_to_go(features_.forward(x), t);
    G = columns_matrix(torch::autograd::grad({V.sum()}, {x})[0]);
  }
  check_finite(G, *value_, t);
  return G;
}

Eigen::MatrixXd ValueGradientController::control(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const {
  return -apply_sigma_transpose(sigma_, X, gradient(X, t));
}

Eigen::VectorXd ValueGradientController::value(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const {
  torch::NoGradGuard ng;
  Eigen::MatrixXd XI(features_.output_dim(), X.cols());
  for (Eigen::Index b = 0; b < X.cols(); ++b) XI.col(b) = features_.value(X.col(b));
  auto V = value_->cost_to_go(rows_tensor(XI, value_->device()), t).to(torch::kCPU).contiguous();
  return Eigen::Map<const Eigen::VectorXd>(V.data_ptr<double>(), X.cols());
}

// ---------------------------------------------------------------- exact LQ

LqController::LqController(const reference::ReducedRiccati& riccati, double T, const systems::FeatureMap& features,
                           const systems::Diffusion& sigma)
    : f_(riccati.features()), T_(T), sigma_(sigma) {
  const auto* W = features.linear_weights();
  if (!W) throw InputError("control.controllers: \"optimal\" (exact LQ) needs linear features");
  W_ = Eigen::MatrixXd(*W);
  Wt_ = W_.transpose();
  if (int(f_.size()) != int(W_.rows()))
    throw InputError("control: the Riccati solution has " + std::to_string(f_.size()) + " features, W has " +
                     std::to_string(W_.rows()) + " rows");
}

Eigen::MatrixXd LqController::gradient(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const {
  Eigen::MatrixXd XI = W_ * X;
  for (size_t i = 0; i < f_.size(); ++i) XI.row(Eigen::Index(i)) *= f_[i].at_horizon(T_ - t).P;
  return Wt_ * XI;
}

Eigen::MatrixXd LqController::control(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const {
  return -apply_sigma_transpose(sigma_, gradient(X, t));
}

double LqController::value(const Eigen::Ref<const Eigen::VectorXd>& x, double t) const {
  Eigen::VectorXd xi = W_ * x;
  double v = 0.0;
  for (size_t i = 0; i < f_.size(); ++i) v += f_[i].cost_to_go(xi[Eigen::Index(i)], T_ - t);
  return v;
}

}  // namespace pirl::control
