// Riccati solutions of linear-quadratic control problems with control cost
// ½|u|² and noise entering like the control (dx = f dt + σ(u dt + dw)), so
// that V = ½xᵀPx + q exactly:
//   −Ṗ = 2Q + AᵀP + PA − P σσᵀ P,   −q̇ = ½ tr(σσᵀP),   P(T) = 2Q_T, q(T) = 0
// for running cost xᵀQx and terminal cost x_TᵀQ_T x_T. Everything is
// parameterised by the horizon τ = T − t, in which these are initial-value
// problems.
#pragma once
#include <functional>
#include <vector>

#include <Eigen/Dense>

#include "reference/exact_solution.hpp"

namespace pirl::reference {

struct OdeOptions {
  double rtol = 1e-12;     // relative tolerance per step (mixed with atol)
  double atol = 1e-12;     // absolute tolerance per step
  long max_steps = 10'000'000;
};

struct OdeSummary {
  long steps = 0;     // accepted steps
  long rejected = 0;  // rejected trial steps
};

// Adaptive Dormand–Prince 5(4) for y' = f(s, y) from s0 to s1 (s1 > s0).
// Throws RuntimeFailure when the step size underflows or max_steps is hit.
Eigen::VectorXd integrate_rk45(const std::function<Eigen::VectorXd(double, const Eigen::VectorXd&)>& f,
                               double s0, double s1, Eigen::VectorXd y, const OdeOptions& opt,
                               OdeSummary* summary = nullptr);

// One feature: dξ = aξ dt + √α (u dt + dB), cost ∫ (r2 ξ² + ½u²) dt + rT ξ_T²
// (reference/NOTES.md, "Scalar LQ in feature space").
class ScalarRiccati {
 public:
  struct State {
    double P = 0.0, q = 0.0;
  };
  ScalarRiccati(double a, double alpha, double r2, double rT);

  // Closed form, written with tanh so that it neither overflows for long
  // horizons nor divides by γ when γ = √(a² + 2αr2) vanishes.
  State at_horizon(double tau) const;
  // The same by adaptive RK45 (cross-check).
  State integrate(double tau, const OdeOptions& opt = {}) const;

  double cost_to_go(double xi, double tau) const;  // V = ½Pξ² + q
  double control(double xi, double tau) const;     // u* = −√α P ξ

 private:
  double a_, alpha_, r2_, rT_;
};

// Full-dimensional: dx = Ax dt + σ(u dt + dw), σ ∈ R^{n×m}.
class MatrixRiccati {
 public:
  struct State {
    Eigen::MatrixXd P;
    double q = 0.0;
    double cost_to_go(const Eigen::Ref<const Eigen::VectorXd>& x) const { return 0.5 * x.dot(P * x) + q; }
  };
  MatrixRiccati(Eigen::MatrixXd A, Eigen::MatrixXd sigma, Eigen::MatrixXd Q, Eigen::MatrixXd QT,
                const OdeOptions& opt = {});

  // States at the given horizons (any order; one backward sweep).
  std::vector<State> at_horizons(const std::vector<double>& taus) const;
  State at_horizon(double tau) const { return at_horizons({tau}).front(); }

 private:
  Eigen::MatrixXd A_, S_, Q_, QT_;  // S = σσᵀ
  OdeOptions opt_;
};

// Q = Σ_i w_i W_iᵀW_i: the state-space matrix of r(Wx) = Σ_i w_i (W_i·x)².
Eigen::MatrixXd feature_quadratic(const Eigen::Ref<const Eigen::MatrixXd>& W,
                                  const Eigen::Ref<const Eigen::VectorXd>& w);

// The reduced Riccati solution: V = Σ_i V_i(ξ_i, T − t), φ = exp(−V).
// Requires riccati_applies(model).
class ReducedRiccati : public ExactSolution {
 public:
  // `check_times`: t values at which the closed form is cross-checked
  // against RK45 (summary().ode_check).
  ReducedRiccati(const reduction::ReducedModel& model, double T, const std::vector<double>& check_times,
                 const ReferenceOptions& opt);
  double value(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const override;
  double cost_to_go(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const override;
  // u* in feature coordinates, one entry per feature: −√α_i P_i ξ_i.
  Eigen::VectorXd control(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const;
  const std::vector<ScalarRiccati>& features() const { return features_; }

 private:
  double T_;
  std::vector<ScalarRiccati> features_;
};

}  // namespace pirl::reference
