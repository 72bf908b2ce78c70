// Feature maps p: R^n -> R^k.
#pragma once
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <utility>

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <c10/core/Device.h>

#include "systems/options.hpp"

namespace at {
class Tensor;
}

namespace pirl::systems {

class FeatureMap {
 public:
  using Csr = Eigen::SparseMatrix<double, Eigen::RowMajor>;
  virtual ~FeatureMap() = default;

  virtual int input_dim() const = 0;
  virtual int output_dim() const = 0;
  virtual Eigen::VectorXd value(const Eigen::Ref<const Eigen::VectorXd>& x) const = 0;
  // B states row-major (X: B×n) -> P (B×k, row-major). The default loops
  // over value(); a TorchScript map evaluates the batch in one call.
  virtual void value_rows(const double* X, int64_t B, double* P) const;
  // Batched and differentiable: X is (B×n), returns (B×k) on X's device and
  // dtype. Used by autograd wherever derivatives of p are needed.
  virtual at::Tensor forward(const at::Tensor& X) const = 0;
  // W for linear maps p(x) = W x (then closed forms apply), else nullptr.
  virtual const Csr* linear_weights() const { return nullptr; }
  // A state x with p(x) = ξ (see each map for which one).
  virtual Eigen::VectorXd lift(const Eigen::Ref<const Eigen::VectorXd>& xi) const = 0;
  // The range I_i of p_i, for validating grids.
  virtual std::pair<double, double> range(int i) const {
    return {-std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
  }
  virtual std::string describe() const = 0;
};

// p(x) = W x. lift(ξ) is the minimum-norm solution Wᵀ(WWᵀ)⁻¹ξ; for the sum of
// L coordinates this is x_i = ξ/L on the range (the paper code's choice).
class LinearFeatures : public FeatureMap {
 public:
  explicit LinearFeatures(Csr W);
  int input_dim() const override { return int(W_.cols()); }
  int output_dim() const override { return int(W_.rows()); }
  Eigen::VectorXd value(const Eigen::Ref<const Eigen::VectorXd>& x) const override { return W_ * x; }
  at::Tensor forward(const at::Tensor& X) const override;
  const Csr* linear_weights() const override { return &W_; }
  Eigen::VectorXd lift(const Eigen::Ref<const Eigen::VectorXd>& xi) const override;
  std::string describe() const override;

 private:
  Csr W_;
  Eigen::MatrixXd gram_inv_;  // (W Wᵀ)⁻¹
};

// p_i(x) = Σ_{j in range i} x_j². lift(ξ) spreads the norm evenly:
// x_j = sqrt(ξ_i / L_i) on range i, 0 elsewhere.
class SquaredNormFeatures : public FeatureMap {
 public:
  SquaredNormFeatures(int n, std::vector<std::pair<int, int>> ranges);
  int input_dim() const override { return n_; }
  int output_dim() const override { return int(ranges_.size()); }
  Eigen::VectorXd value(const Eigen::Ref<const Eigen::VectorXd>& x) const override;
  at::Tensor forward(const at::Tensor& X) const override;
  Eigen::VectorXd lift(const Eigen::Ref<const Eigen::VectorXd>& xi) const override;
  std::pair<double, double> range(int i) const override {
    return {0.0, std::numeric_limits<double>::infinity()};
  }
  std::string describe() const override;

 private:
  int n_;
  std::vector<std::pair<int, int>> ranges_;
};

// A learned encoder exported as TorchScript (models/autoencoder.hpp, or any
// module whose forward maps (B×n) states to (B×k) features, differentiably).
// lift(ξ) solves p(x) = ξ by Gauss–Newton minimum-norm steps from the
// module's `centre` buffer (the training box centre) or the origin.
class TorchScriptFeatures : public FeatureMap {
 public:
  // Throws InputError naming `where` when the file does not load, has no
  // forward, or does not map n inputs to k outputs.
  // The module is loaded onto `device` (the run's) and evaluates there;
  // forward() returns on the caller's device.
  // `method` names the map: forward for an encoder; features for a problem
  // module (systems/user_module.hpp), which computes in float64 and may
  // declare each feature's natural range (`bounds`, empty: unbounded).
  TorchScriptFeatures(const std::string& path, int n, int k, const std::string& where = "features.path",
                      c10::Device device = c10::kCPU, const std::string& method = "forward",
                      std::vector<std::pair<double, double>> bounds = {});
  ~TorchScriptFeatures() override;
  int input_dim() const override { return n_; }
  int output_dim() const override { return k_; }
  Eigen::VectorXd value(const Eigen::Ref<const Eigen::VectorXd>& x) const override;
  void value_rows(const double* X, int64_t B, double* P) const override;
  at::Tensor forward(const at::Tensor& X) const override;
  Eigen::VectorXd lift(const Eigen::Ref<const Eigen::VectorXd>& xi) const override;
  std::pair<double, double> range(int i) const override;
  std::string describe() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int n_, k_;
  std::string path_;
};

// Builds the map of a validated spec for an n-dimensional system.
// A learned (TorchScript) map is loaded onto `device`; analytic maps follow
// their input's device.
std::unique_ptr<FeatureMap> make_features(const FeatureSpec& spec, int n, c10::Device device = c10::kCPU);

}  // namespace pirl::systems
