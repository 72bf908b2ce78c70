// r(ξ): running and terminal cost (value problems) or barrier (safety), on features.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "core/choices.hpp"
#include "systems/options.hpp"

namespace at {
class Tensor;
}

namespace pirl::systems {

class UserModule;

// The decoder g of a learned feature map (the `decode` method of the
// encoder.pt that `pirl features` exports): an MLP R^k -> R with a smooth
// activation, and the box of ξ̂ values of the states it was trained on.
// Outside that box g was never fitted, so the cost it defines is
//   r̂(ξ) = g(clamp(ξ, lower − span/2, upper + span/2)),  span = upper − lower,
// constant beyond half a box width past the data (where a tanh decoder
// saturates anyway). Evaluated in double precision.
struct DecoderNet {
  std::vector<Eigen::MatrixXd> W;  // layer l: (out × in)
  std::vector<Eigen::VectorXd> b;
  Activation activation = Activation::tanh;
  Eigen::VectorXd lower, upper;    // ξ̂ range of the training states (buffers xi_lower, xi_upper)
  std::string path;

  int k() const { return int(W.front().cols()); }
  Eigen::VectorXd clamp_lo() const { return lower - 0.5 * (upper - lower); }
  Eigen::VectorXd clamp_hi() const { return upper + 0.5 * (upper - lower); }
  // g(ξ) itself (no clamping).
  double net(const Eigen::Ref<const Eigen::VectorXd>& xi) const;
  // r̂(ξ) = g(clamp(ξ)).
  double operator()(const Eigen::Ref<const Eigen::VectorXd>& xi) const;
  // Throws InputError naming `where` when the file does not load, has no
  // decode method or no xi_lower / xi_upper buffers, or decodes from other
  // than k features.
  static DecoderNet load(const std::string& path, int k, const std::string& where);
};

class FeatureCost {
 public:
  FeatureCost() = default;
  explicit FeatureCost(CostSpec spec);

  const CostSpec& spec() const { return spec_; }
  int dim() const;
  bool is_quadratic() const { return spec_.kind == CostSpec::Kind::quadratic; }
  // The learned cost's network (decoder kind), else nullptr.
  const DecoderNet* decoder() const { return decoder_.get(); }
  // The problem module behind r or r_T (module kind or terminal_module), else nullptr.
  const UserModule* module() const { return user_.get(); }
  bool module_running() const { return spec_.kind == CostSpec::Kind::module; }
  bool module_terminal() const { return spec_.terminal_module; }

  double running(const Eigen::Ref<const Eigen::VectorXd>& xi) const;
  double terminal(const Eigen::Ref<const Eigen::VectorXd>& xi) const;
  // Barrier value; the safe set is {ξ : r(ξ) ≥ 0}.
  double barrier(const Eigen::Ref<const Eigen::VectorXd>& xi) const { return running(xi); }

  // `lanes` states stored feature-major (xi[i * lanes + l]) -> out[l]: the
  // samplers' layout, one module call per batch (any kind).
  void running_lanes(const double* xi, int lanes, double* out) const;
  void terminal_lanes(const double* xi, int lanes, double* out) const;

  // Batched and differentiable versions: XI is (B×k), returns (B×1).
  at::Tensor running_torch(const at::Tensor& XI) const;
  at::Tensor terminal_torch(const at::Tensor& XI) const;

  std::string describe() const;

 private:
  CostSpec spec_;
  std::shared_ptr<const DecoderNet> decoder_;  // decoder kind: loaded once, shared by copies
  std::shared_ptr<const UserModule> user_;     // module kind / module terminal cost
};

}  // namespace pirl::systems
