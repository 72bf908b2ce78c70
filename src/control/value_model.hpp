// Value functions in feature space, V(ξ, t) = −log φ(ξ, t), as differentiable
// torch functions: the source of every value-based controller.
#pragma once
#include <memory>
#include <string>

#include <torch/torch.h>

#include "models/field.hpp"
#include "reference/riccati.hpp"

namespace pirl::control {

class ValueModel {
 public:
  virtual ~ValueModel() = default;
  virtual int k() const = 0;
  // V at the rows of XI (B×k, float64) and time t: (B×1) float64 on XI's
  // device, differentiable with respect to XI. The model itself evaluates on
  // device(); inputs elsewhere are moved there and the result moved back.
  virtual torch::Tensor cost_to_go(const torch::Tensor& XI, double t) const = 0;
  // Where the model evaluates (the run's device); callers create inputs there.
  virtual c10::Device device() const { return c10::kCPU; }
  // True when V is computed directly (no exp/log round trip), so its gradient
  // stays finite where φ underflows.
  virtual bool log_space() const { return true; }
  virtual std::string describe() const = 0;
};

// A TorchScript value model. pirl's export (models::export_torchscript) has a
// neg_log(xi, t) method, which is used; any other module with forward(xi, t)
// -> φ works too, through V = −log φ (then log_space() is false). `expected_k`
// (> 0) is checked against the module's `k` attribute when it has one.
// The module is loaded onto `device` (the run's). Throws InputError naming
// `where` when the file cannot be used.
std::shared_ptr<ValueModel> load_value_model(const std::string& path, int expected_k = 0,
                                             const std::string& where = "control.model",
                                             c10::Device device = c10::kCPU);

// An in-memory PINN with the value_exp transform (uses PinnField::neg_log);
// it evaluates where its parameters are.
std::shared_ptr<ValueModel> field_value_model(models::PinnField field);

// The exact V = Σ_i ½P_i(T − t)ξ_i² + q_i(T − t) of the reduced Riccati solution.
std::shared_ptr<ValueModel> riccati_value_model(const reference::ReducedRiccati& riccati, double T);

}  // namespace pirl::control
