// dx = f(x) dt + σ (u dt + dw), with σ a constant n×m matrix.
#pragma once
#include <cstdint>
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

class UserModule;

// Diffusion σ ∈ R^{n×m}: constant (scalar·I, diagonal or dense), or the
// state-dependent σ(x) of a problem module (kind module).
class Diffusion {
 public:
  Diffusion() = default;
  Diffusion(const DiffusionSpec& spec, int n);

  DiffusionSpec::Kind kind() const { return kind_; }
  int rows() const { return n_; }
  int cols() const { return m_; }
  double scalar() const { return scalar_; }
  const Eigen::VectorXd& diagonal() const { return diag_; }  // scalar and diagonal kinds
  Eigen::MatrixXd matrix() const;                            // n×m; throws InputError for a state-dependent σ
  bool state_dependent() const { return kind_ == DiffusionSpec::Kind::module; }
  // σ(x) returns its diagonal [N, n] (module kind).
  bool diagonal_form() const { return diagonal_form_; }
  // σ(X) at a batch X (N×n), differentiable: [N, n, m], or [N, n] for a
  // diagonal σ(x). Module kind only.
  at::Tensor at(const at::Tensor& X) const;
  // σ(x) as a dense n×m matrix at one state (any kind).
  Eigen::MatrixXd matrix_at(const Eigen::Ref<const Eigen::VectorXd>& x) const;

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
  bool diagonal_form_ = false;
  std::shared_ptr<const UserModule> user_;
};

class Sde {
 public:
  // Builds the system; for safety problems the nominal feedback u = Kx is
  // folded into the drift (f + σK x), since that is the process to simulate.
  static Sde from_options(const SystemOptions& opt, bool include_nominal);

  int dim() const { return n_; }
  int noise_dim() const { return sigma_.cols(); }
  bool is_linear() const { return kind_ == DriftSpec::Kind::linear; }
  // Some part (drift or σ) comes from a problem module.
  bool has_module() const { return kind_ == DriftSpec::Kind::module || sigma_.state_dependent(); }
  // The drift matrix (nominal feedback included), for linear systems.
  const LinearOperator& A() const { return A_; }
  const Diffusion& sigma() const { return sigma_; }
  DriftSpec::Kind drift_kind() const { return kind_; }
  double theta() const { return theta_; }

  Eigen::VectorXd drift(const Eigen::Ref<const Eigen::VectorXd>& x) const;
  // Batched drift for autograd: X is (B×n), returns (B×n).
  at::Tensor drift_torch(const at::Tensor& X) const;
  // One Euler–Maruyama step of B paths stored row-major (X: B×n, Z: B×m
  // standard normals): Xn = X + f(X) dt + σ(X) Z √dt, in batched calls (one
  // drift and one σ(x) call of a problem module per step).
  // `noise_scale` multiplies σ(X) Z (default √dt; 1 when Z is already the
  // step's increment, e.g. u dt + dW of a controlled step).
  void euler_rows(const double* X, const double* Z, int64_t B, double dt, double* Xn, double noise_scale = -1.0) const;

  std::string describe() const;

 private:
  int n_ = 0;
  DriftSpec::Kind kind_ = DriftSpec::Kind::linear;
  LinearOperator A_;
  double theta_ = 1.0;
  Diffusion sigma_;
  std::shared_ptr<const UserModule> user_;  // module drift
};

}  // namespace pirl::systems
