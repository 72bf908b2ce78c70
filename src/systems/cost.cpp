#include "systems/cost.hpp"

#include <sstream>

#include <torch/torch.h>

namespace pirl::systems {

FeatureCost::FeatureCost(CostSpec spec) : spec_(std::move(spec)) {
  if (spec_.kind == CostSpec::Kind::quadratic && spec_.terminal_weights.size() == 0)
    spec_.terminal_weights = spec_.weights;
}

int FeatureCost::dim() const {
  return int(spec_.kind == CostSpec::Kind::quadratic ? spec_.weights.size() : spec_.C.cols());
}

double FeatureCost::running(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  if (spec_.kind == CostSpec::Kind::quadratic) return spec_.weights.dot(xi.cwiseAbs2());
  return (spec_.C * xi + spec_.d).minCoeff();
}

double FeatureCost::terminal(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  if (spec_.kind == CostSpec::Kind::quadratic) return spec_.terminal_weights.dot(xi.cwiseAbs2());
  return running(xi);
}

static at::Tensor to_tensor(const Eigen::VectorXd& v, const at::Tensor& like) {
  return torch::tensor(std::vector<double>(v.data(), v.data() + v.size()), torch::kFloat64)
      .to(like.options());
}

at::Tensor FeatureCost::running_torch(const at::Tensor& XI) const {
  if (spec_.kind == CostSpec::Kind::quadratic)
    return (XI.pow(2) * to_tensor(spec_.weights, XI)).sum(1, /*keepdim=*/true);
  std::vector<double> c(size_t(spec_.C.size()));
  for (int j = 0; j < spec_.C.rows(); ++j)
    for (int i = 0; i < spec_.C.cols(); ++i) c[size_t(j * spec_.C.cols() + i)] = spec_.C(j, i);
  auto C = torch::tensor(c, torch::kFloat64).view({spec_.C.rows(), spec_.C.cols()}).to(XI.options());
  auto affine = torch::mm(XI, C.t()) + to_tensor(spec_.d, XI);
  return std::get<0>(affine.min(1, /*keepdim=*/true));
}

at::Tensor FeatureCost::terminal_torch(const at::Tensor& XI) const {
  if (spec_.kind == CostSpec::Kind::quadratic)
    return (XI.pow(2) * to_tensor(spec_.terminal_weights, XI)).sum(1, true);
  return running_torch(XI);
}

std::string FeatureCost::describe() const {
  std::ostringstream s;
  if (spec_.kind == CostSpec::Kind::quadratic) {
    s << "r(xi) = sum_i w_i xi_i^2, w = [" << spec_.weights.transpose() << "]";
  } else {
    s << "r(xi) = min_j (C_j . xi + d_j), " << spec_.C.rows() << " pieces";
  }
  return s.str();
}

}  // namespace pirl::systems
