// Batched Euler–Maruyama pieces of dx = f(x) dt + σ(u dt + dw) and of the
// cost c(x) = r(p(x)), one state per column, shared by the closed-loop
// simulation and the importance-sampling refinement.
#pragma once
#include <cstdint>

#include <Eigen/Dense>
#include <Eigen/Sparse>

#include "core/rng_streams.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::control {

class BatchDynamics {
 public:
  BatchDynamics(const systems::Sde& sde, const systems::FeatureMap& features, const systems::FeatureCost& cost);

  int n() const { return n_; }
  int m() const { return m_; }
  int k() const { return k_; }

  Eigen::MatrixXd features(const Eigen::Ref<const Eigen::MatrixXd>& X) const;  // k×B
  // Scratch matrices of one caller (reused across steps: no allocations per step).
  struct Workspace {
    Eigen::MatrixXd drift, noise;
  };
  // X ← X + dt f(X) + σ(U dt + dW); U may be null (no control).
  void step(Eigen::MatrixXd& X, const Eigen::MatrixXd* U, const Eigen::Ref<const Eigen::MatrixXd>& dW, double dt,
            Workspace& ws) const;
  Eigen::VectorXd running(const Eigen::Ref<const Eigen::MatrixXd>& XI) const;   // r(ξ) per column
  Eigen::VectorXd terminal(const Eigen::Ref<const Eigen::MatrixXd>& XI) const;  // r_T(ξ) per column

 private:
  const systems::Sde& sde_;
  const systems::FeatureMap& features_;
  const systems::FeatureCost& cost_;
  int n_, m_, k_;
  // A in CSR form, applied to one state (column) at a time: Eigen's sparse
  // times dense product strides across the rows of the batch instead.
  const systems::FeatureMap::Csr* A_ = nullptr;
  // Linear features as a dense k×n matrix: k is small, and a dense product
  // vectorises, while a sparse one serialises on the k accumulators.
  Eigen::MatrixXd W_;
  bool linear_features_ = false;
};

// Philox stream ids of the control command (core/rng_streams.hpp): a 16-bit
// tag, then three 16-bit indices.
using streams::control_stream;

}  // namespace pirl::control
