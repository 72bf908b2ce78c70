// Feedback laws u(x, t) for dx = f dt + σ(u dt + dw), evaluated on batches
// of states (one state per column), and the optimal control they stand for:
//   u*(x, t) = −σᵀ ∇ₓV(x, t),   V(x, t) = V_ξ(p(x), t)
// so ∇ₓV = J_p(x)ᵀ ∇_ξV: Wᵀ∇_ξV for linear features p(x) = Wx, autograd
// through FeatureMap::forward otherwise.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "control/value_model.hpp"
#include "reference/riccati.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::control {

// p(x) for a batch of states (n×B) as k×B: W·X for linear maps, one
// batched forward otherwise (no gradient).
Eigen::MatrixXd feature_values(const systems::FeatureMap& features, const Eigen::Ref<const Eigen::MatrixXd>& X);

class Controller {
 public:
  virtual ~Controller() = default;
  virtual std::string name() const = 0;
  // X: n×B states, one per column, all at time t. Returns U: m×B.
  // Implementations are safe to call from several threads at once.
  virtual Eigen::MatrixXd control(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const = 0;
};

class ZeroController : public Controller {
 public:
  explicit ZeroController(int m) : m_(m) {}
  std::string name() const override { return "zero"; }
  Eigen::MatrixXd control(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const override {
    return Eigen::MatrixXd::Zero(m_, X.cols());
  }

 private:
  int m_;
};

// The gradient of a value model, pulled back to state space.
class ValueGradientController : public Controller {
 public:
  ValueGradientController(std::string name, std::shared_ptr<const ValueModel> value,
                          const systems::FeatureMap& features, const systems::Diffusion& sigma);
  std::string name() const override { return name_; }
  Eigen::MatrixXd control(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const override;
  // ∇ₓV (n×B). Throws RuntimeFailure when a gradient is not finite.
  Eigen::MatrixXd gradient(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const;
  // V(p(x), t) per column (B).
  Eigen::VectorXd value(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const;
  const ValueModel& model() const { return *value_; }

 private:
  std::string name_;
  std::shared_ptr<const ValueModel> value_;
  const systems::FeatureMap& features_;
  const systems::Diffusion& sigma_;
  // Linear features: W (k×n) and Wᵀ, dense (see BatchDynamics).
  bool linear_ = false;
  Eigen::MatrixXd W_, Wt_;
};

// The exact optimal control of a linear-quadratic problem with an exact
// reduction onto linear features: u = −σᵀWᵀ(P_i(T − t) ξ_i)_i from the
// closed-form scalar Riccati solutions (reference/NOTES.md).
class LqController : public Controller {
 public:
  // Throws InputError when the features are not linear.
  LqController(const reference::ReducedRiccati& riccati, double T, const systems::FeatureMap& features,
               const systems::Diffusion& sigma);
  std::string name() const override { return "optimal"; }
  Eigen::MatrixXd control(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const override;
  Eigen::MatrixXd gradient(const Eigen::Ref<const Eigen::MatrixXd>& X, double t) const;
  // The exact optimal expected cost from x at time t.
  double value(const Eigen::Ref<const Eigen::VectorXd>& x, double t) const;

 private:
  std::vector<reference::ScalarRiccati> f_;
  double T_;
  Eigen::MatrixXd W_, Wt_;  // dense (see BatchDynamics)
  const systems::Diffusion& sigma_;
};

// The Jacobian J_p(x) (k×n) of the features at one state: W for linear maps,
// autograd through FeatureMap::forward otherwise.
Eigen::MatrixXd feature_jacobian(const systems::FeatureMap& features, const Eigen::Ref<const Eigen::VectorXd>& x);

// σ applied to the columns of V (m×B -> n×B), and σᵀ to those of G (n×B -> m×B).
Eigen::MatrixXd apply_sigma(const systems::Diffusion& sigma, const Eigen::Ref<const Eigen::MatrixXd>& V);
Eigen::MatrixXd apply_sigma_transpose(const systems::Diffusion& sigma, const Eigen::Ref<const Eigen::MatrixXd>& G);
// σ(x_b)ᵀ g_b at the states X (n×B): any σ, a state-dependent one included.
Eigen::MatrixXd apply_sigma_transpose(const systems::Diffusion& sigma, const Eigen::Ref<const Eigen::MatrixXd>& X,
                                      const Eigen::Ref<const Eigen::MatrixXd>& G);

}  // namespace pirl::control
