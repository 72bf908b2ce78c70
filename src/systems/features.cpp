#include "systems/features.hpp"

#include <sstream>

#include <torch/script.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/rng.hpp"

namespace pirl::systems {

LinearFeatures::LinearFeatures(Csr W) : W_(std::move(W)) {
  W_.makeCompressed();
  Eigen::MatrixXd gram = Eigen::MatrixXd(W_ * W_.transpose());
  Eigen::FullPivLU<Eigen::MatrixXd> lu(gram);
  if (!lu.isInvertible()) throw InputError("features: the rows of W are linearly dependent");
  gram_inv_ = lu.inverse();
}

at::Tensor LinearFeatures::forward(const at::Tensor& X) const {
  Eigen::MatrixXd Wd = Eigen::MatrixXd(W_);  // k×n; k is small
  auto Wt = torch::from_blob(Wd.data(), {Wd.cols(), Wd.rows()}, torch::kFloat64)
                .clone();  // column-major k×n == row-major n×k, i.e. Wᵀ
  return torch::mm(X, Wt.to(X.options()));
}

Eigen::VectorXd LinearFeatures::lift(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  return W_.transpose() * (gram_inv_ * xi);
}

std::string LinearFeatures::describe() const {
  std::ostringstream s;
  s << "linear W (" << W_.rows() << "x" << W_.cols() << ", nnz " << W_.nonZeros() << ")";
  return s.str();
}

SquaredNormFeatures::SquaredNormFeatures(int n, std::vector<std::pair<int, int>> ranges)
    : n_(n), ranges_(std::move(ranges)) {}

Eigen::VectorXd SquaredNormFeatures::value(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  Eigen::VectorXd p(ranges_.size());
  for (size_t i = 0; i < ranges_.size(); ++i) {
    auto [a, b] = ranges_[i];
    p[Eigen::Index(i)] = x.segment(a, b - a + 1).squaredNorm();
  }
  return p;
}

at::Tensor SquaredNormFeatures::forward(const at::Tensor& X) const {
  std::vector<at::Tensor> cols;
  for (auto [a, b] : ranges_) cols.push_back(X.slice(1, a, b + 1).pow(2).sum(1));
  return torch::stack(cols, 1);
}

Eigen::VectorXd SquaredNormFeatures::lift(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  Eigen::VectorXd x = Eigen::VectorXd::Zero(n_);
  for (size_t i = 0; i < ranges_.size(); ++i) {
    auto [a, b] = ranges_[i];
    int L = b - a + 1;
    x.segment(a, L).setConstant(std::sqrt(std::max(0.0, xi[Eigen::Index(i)]) / L));
  }
  return x;
}

std::string SquaredNormFeatures::describe() const {
  std::ostringstream s;
  s << "squared norm over " << ranges_.size() << " index range(s)";
  return s.str();
}

void FeatureMap::value_rows(const double* X, int64_t B, double* P) const {
  const int n = input_dim(), k = output_dim();
  for (int64_t b = 0; b < B; ++b) {
    const Eigen::VectorXd p = value(Eigen::Map<const Eigen::VectorXd>(X + b * n, n));
    std::copy(p.data(), p.data() + k, P + b * k);
  }
}

struct TorchScriptFeatures::Impl {
  mutable torch::jit::Module module;
  torch::ScalarType dtype = torch::kFloat32;
  c10::Device device = c10::kCPU;
  Eigen::VectorXd start;
  std::string method = "forward";
  bool problem_module = false;  // a problem module's features(x), not an encoder's forward
  bool has_lift = false;  // a problem module's own lift(xi)
  std::vector<std::pair<double, double>> bounds;
};

TorchScriptFeatures::TorchScriptFeatures(const std::string& path, int n, int k, const std::string& where,
                                         c10::Device device, const std::string& method,
                                         std::vector<std::pair<double, double>> bounds)
    : impl_(std::make_unique<Impl>()), n_(n), k_(k), path_(path) {
  impl_->device = device;
  impl_->method = method;
  impl_->problem_module = method != "forward";
  impl_->bounds = std::move(bounds);
  try {
    impl_->module = torch::jit::load(path, device);
  } catch (const c10::Error& e) {
    throw InputError(where + ": \"" + path + "\" is not a loadable TorchScript encoder: " + e.what_without_backtrace());
  }
  if (!impl_->module.find_method(method))
    throw InputError(where + ": \"" + path + "\" has no " + method + "(x) method");
  if (impl_->problem_module) {
    // A problem module (validated where the config entered): float64, and a
    // Gauss–Newton start off the origin, where a norm's gradient vanishes.
    impl_->dtype = torch::kFloat64;
    impl_->has_lift = bool(impl_->module.find_method("lift"));
    RandomStream rng(0x5eed, 0);
    impl_->start.resize(n);
    for (int j = 0; j < n; ++j) impl_->start[j] = rng.normal() / std::sqrt(double(n));
    return;
  }
  for (const auto& p : impl_->module.parameters()) {
    impl_->dtype = p.scalar_type();
    break;
  }
  if (impl_->module.hasattr("n") && impl_->module.attr("n").toInt() != n)
    throw InputError(where + ": \"" + path + "\" encodes n = " + std::to_string(impl_->module.attr("n").toInt()) +
                     " states, but system.dim = " + std::to_string(n));
  impl_->start = Eigen::VectorXd::Zero(n);
  for (const auto& b : impl_->module.named_buffers())
    if (b.name == "centre" && b.value.numel() == n) {
      at::Tensor c = b.value.to(torch::kFloat64).contiguous().view({-1});
      for (int j = 0; j < n; ++j) impl_->start[j] = c[j].item<double>();
    }
  at::Tensor probe;
  try {
    torch::NoGradGuard g;
    probe = impl_->module.forward({torch::zeros({2, n}, torch::TensorOptions().dtype(impl_->dtype).device(device))}).toTensor();
  } catch (const std::exception& e) {
    throw InputError(where + ": \"" + path + "\" fails on a (2x" + std::to_string(n) + ") batch of states: " + e.what());
  }
  if (probe.dim() != 2 || probe.size(0) != 2 || probe.size(1) != k)
    throw InputError(where + ": \"" + path + "\" maps (2x" + std::to_string(n) + ") states to " +
                     c10::str(probe.sizes()) + ", expected (2x" + std::to_string(k) + "): features.k = " +
                     std::to_string(k));
}

TorchScriptFeatures::~TorchScriptFeatures() = default;

at::Tensor TorchScriptFeatures::forward(const at::Tensor& X) const {
  // The module runs where it was loaded (the run's device); the result goes
  // back to the caller's device and dtype.
  if (impl_->problem_module)
    return impl_->module.get_method(impl_->method)({X.to(impl_->device, impl_->dtype)}).toTensor().to(X.options());
  return impl_->module.forward({X.to(impl_->device, impl_->dtype)}).toTensor().to(X.options());
}

void TorchScriptFeatures::value_rows(const double* X, int64_t B, double* P) const {
  torch::NoGradGuard g;
  at::Tensor out = forward(torch::from_blob(const_cast<double*>(X), {B, n_}, torch::kFloat64))
                       .to(torch::kCPU, torch::kFloat64)
                       .contiguous();
  std::copy(out.data_ptr<double>(), out.data_ptr<double>() + B * k_, P);
}

std::pair<double, double> TorchScriptFeatures::range(int i) const {
  if (size_t(i) < impl_->bounds.size()) return impl_->bounds[size_t(i)];
  return FeatureMap::range(i);
}

Eigen::VectorXd TorchScriptFeatures::value(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  torch::NoGradGuard g;
  Eigen::VectorXd xc = x;
  at::Tensor X = torch::from_blob(xc.data(), {1, n_}, torch::kFloat64).clone();
  at::Tensor P = forward(X).contiguous();
  Eigen::VectorXd out(k_);
  for (int i = 0; i < k_; ++i) out[i] = P[0][i].item<double>();
  return out;
}

Eigen::VectorXd TorchScriptFeatures::lift(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  if (impl_->has_lift) {
    torch::NoGradGuard g;
    Eigen::VectorXd c = xi;
    at::Tensor X = impl_->module.get_method("lift")({torch::from_blob(c.data(), {1, k_}, torch::kFloat64).clone()})
                       .toTensor()
                       .to(torch::kCPU, torch::kFloat64)
                       .contiguous();
    if (X.numel() != n_)
      throw RuntimeFailure("features: lift(xi) of " + path_ + " returned " + std::to_string(X.numel()) +
                           " entries for one xi, expected n = " + std::to_string(n_));
    return Eigen::Map<const Eigen::VectorXd>(X.data_ptr<double>(), n_);
  }
  Eigen::VectorXd x = impl_->start;
  for (int it = 0; it < 100; ++it) {
    torch::AutoGradMode on(true);
    at::Tensor X = torch::from_blob(x.data(), {1, n_}, torch::kFloat64).clone().requires_grad_(true);
    at::Tensor P = forward(X);
    Eigen::VectorXd r(k_);
    Eigen::MatrixXd J(k_, n_);
    for (int i = 0; i < k_; ++i) {
      r[i] = P[0][i].item<double>() - xi[i];
      at::Tensor g = torch::autograd::grad({P[0][i]}, {X}, {}, /*retain_graph=*/true)[0].contiguous();
      for (int j = 0; j < n_; ++j) J(i, j) = g[0][j].item<double>();
    }
    if (r.norm() <= 1e-10 * (1.0 + xi.norm())) return x;
    // Minimum-norm step: x -= Jᵀ (J Jᵀ)⁻¹ r.
    Eigen::MatrixXd JJt = J * J.transpose();
    x -= J.transpose() * JJt.ldlt().solve(r);
  }
  Eigen::VectorXd p = value(x);
  if (!((p - xi).norm() <= 1e-6 * (1.0 + xi.norm())))
    throw RuntimeFailure("features: the encoder " + path_ + " does not reach xi (|p(x) - xi| = " +
                         std::to_string((p - xi).norm()) + " after 100 Gauss-Newton steps); is xi in its range?");
  return x;
}

std::string TorchScriptFeatures::describe() const {
  if (impl_->problem_module)
    return impl_->method + "(x) of " + path_ + " (n = " + std::to_string(n_) + ", k = " + std::to_string(k_) + ")";
  return "torchscript encoder " + path_ + " (n = " + std::to_string(n_) + ", k = " + std::to_string(k_) + ")";
}

std::unique_ptr<FeatureMap> make_features(const FeatureSpec& spec, int n, c10::Device device) {
  switch (spec.kind) {
    case FeatureSpec::Kind::linear: {
      FeatureMap::Csr W = spec.W.sparseView();
      return std::make_unique<LinearFeatures>(std::move(W));
    }
    case FeatureSpec::Kind::sum: {
      std::vector<Eigen::Triplet<double>> t;
      for (size_t i = 0; i < spec.ranges.size(); ++i)
        for (int j = spec.ranges[i].first; j <= spec.ranges[i].second; ++j) t.emplace_back(int(i), j, 1.0);
      FeatureMap::Csr W(Eigen::Index(spec.ranges.size()), n);
      W.setFromTriplets(t.begin(), t.end());
      return std::make_unique<LinearFeatures>(std::move(W));
    }
    case FeatureSpec::Kind::squared_norm:
      return std::make_unique<SquaredNormFeatures>(n, spec.ranges);
    case FeatureSpec::Kind::torchscript:
      return std::make_unique<TorchScriptFeatures>(spec.path, n, spec.k, "features.path", device);
    case FeatureSpec::Kind::module:
      return std::make_unique<TorchScriptFeatures>(spec.path, n, spec.k, "features", device, "features", spec.bounds);
  }
  throw InputError("features.type: unknown kind");
}

}  // namespace pirl::systems
