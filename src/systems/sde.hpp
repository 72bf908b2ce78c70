// dx = f(x) dt + σ (u dt + dw), with σ a constant n×m matrix.
#pragma once
#include <memory>
#include <optional>
#include <string>

#include <Eigen/Dense>

#include "systems/linear_operator.hpp"
#include "systems/options.hpp"

namespace at {
class Tensor;
}

namespace pirl::systems {

// Constant diffusion σ ∈ R^{n×m}: scalar·I, diagonal or dense.
class Diffusion {
 public:
  Diffusion() = default;
  Diffusion(const DiffusionSpec& spec, int n);

  DiffusionSpec::Kind kind() const { return kind_; }
  int rows() const { return n_; }
  int cols() const { return m_; }
  double scalar() const { return scalar_; }
  const Eigen::VectorXd& diagonal() const { return diag_; }  // scalar and diagonal kinds
  Eigen::MatrixXd matrix() const;                            // n×m

  Eigen::VectorXd apply(const Eigen::Ref<const Eigen::VectorXd>& w) const;            // σ w
  Eigen::VectorXd apply_transpose(const Eigen::Ref<const Eigen::VectorXd>& v) const;  // σᵀ v
  // vᵀ σ σᵀ u without forming σσᵀ.
  double quadratic(const Eigen::Ref<const Eigen::VectorXd>& v,
                   const Eigen::Ref<const Eigen::VectorXd>& u) const;

 private:
  DiffusionSpec::Kind kind_ = DiffusionSpec::Kind::scalar;
  int n_ = 0, m_ = 0;
  double scalar_ = 1.0;
  Eigen::VectorXd diag_;
  Eigen::MatrixXd dense_;
};

class Sde {
 public:
  // Builds the system; for safety problems the nominal feedback u = Kx is
  // folded into the drift (f + σK x), since that is the process to simulate.
  static Sde from_options(const SystemOptions& opt, bool include_nominal);

  int dim() const { return n_; }
  int noise_dim() const { return sigma_.cols(); }
  bool is_linear() const { return kind_ == DriftSpec::Kind::linear; }
  // The drift matrix (nominal feedback included), for linear systems.
  const LinearOperator& A() const { return A_; }
  const Diffusion& sigma() const { return sigma_; }
  DriftSpec::Kind drift_kind() const { return kind_; }
  double theta() const { return theta_; }

  Eigen::VectorXd drift(const Eigen::Ref<const Eigen::VectorXd>& x) const;
  // Batched drift for autograd: X is (B×n), returns (B×n).
  at::Tensor drift_torch(const at::Tensor& X) const;

  std::string describe() const;

 private:
  int n_ = 0;
  DriftSpec::Kind kind_ = DriftSpec::Kind::linear;
  LinearOperator A_;
  double theta_ = 1.0;
  Diffusion sigma_;
};

}  // namespace pirl::systems
