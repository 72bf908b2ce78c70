// r(ξ): running and terminal cost (value problems) or barrier (safety), on features.
#pragma once
#include <string>

#include <Eigen/Dense>

#include "systems/options.hpp"

namespace at {
class Tensor;
}

namespace pirl::systems {

class FeatureCost {
 public:
  FeatureCost() = default;
  explicit FeatureCost(CostSpec spec);

  const CostSpec& spec() const { return spec_; }
  int dim() const;
  bool is_quadratic() const { return spec_.kind == CostSpec::Kind::quadratic; }

  double running(const Eigen::Ref<const Eigen::VectorXd>& xi) const;
  double terminal(const Eigen::Ref<const Eigen::VectorXd>& xi) const;
  // Barrier value; the safe set is {ξ : r(ξ) ≥ 0}.
  double barrier(const Eigen::Ref<const Eigen::VectorXd>& xi) const { return running(xi); }

  // Batched and differentiable versions: XI is (B×k), returns (B×1).
  at::Tensor running_torch(const at::Tensor& XI) const;
  at::Tensor terminal_torch(const at::Tensor& XI) const;

  std::string describe() const;

 private:
  CostSpec spec_;
};

}  // namespace pirl::systems
