#include "systems/features.hpp"

#include <sstream>

#include <torch/torch.h>

#include "core/error.hpp"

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
  return torch::mm(X, Wt.to(X.scalar_type()));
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

std::unique_ptr<FeatureMap> make_features(const FeatureSpec& spec, int n) {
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
      throw InputError("features.type: \"torchscript\" encoders are not supported yet");
  }
  throw InputError("features.type: unknown kind");
}

}  // namespace pirl::systems
