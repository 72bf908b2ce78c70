#include "control/value_model.hpp"

#include <filesystem>
#include <mutex>
#include <sstream>

#include <torch/csrc/jit/runtime/graph_executor.h>
#include <torch/script.h>

#include "core/error.hpp"
#include "models/choices.hpp"

namespace pirl::control {

namespace {

class ScriptValueModel : public ValueModel {
 public:
  ScriptValueModel(torch::jit::Module m, std::string path, int k, bool has_neg_log, torch::ScalarType dtype,
                   c10::Device device)
      : m_(std::move(m)), path_(std::move(path)), k_(k), neg_log_(has_neg_log), dtype_(dtype), device_(device) {}

  int k() const override { return k_; }
  bool log_space() const override { return neg_log_; }
  c10::Device device() const override { return device_; }

  torch::Tensor cost_to_go(const torch::Tensor& XI, double t) const override {
    // The graph executor's optimised runs (after profiling runs, per input
    // shape) round float32 differently from the first ones, so results would
    // depend on which thread met which block first; run it unoptimised.
    torch::jit::GraphOptimizerEnabledGuard plain(false);
    const auto back = XI.options().dtype(torch::kFloat64);
    auto xi = XI.to(device_, dtype_);
    auto tt = torch::full({XI.size(0), 1}, t, torch::TensorOptions().dtype(dtype_).device(device_));
    if (neg_log_) return m_.get_method("neg_log")({xi, tt}).toTensor().to(back).reshape({-1, 1});
    return -torch::log(m_.forward({xi, tt}).toTensor().to(back)).reshape({-1, 1});
  }

  std::string describe() const override {
    return "TorchScript " + path_ + (neg_log_ ? " (neg_log: V in log space)" : " (forward: V = -log phi)");
  }

 private:
  mutable torch::jit::Module m_;  // methods are not const; calls do not change the module
  std::string path_;
  int k_;
  bool neg_log_;
  torch::ScalarType dtype_;
  c10::Device device_;
};

class FieldValueModel : public ValueModel {
 public:
  explicit FieldValueModel(models::PinnField f) : f_(std::move(f)) {
    TORCH_CHECK(f_->options().output == models::OutputTransform::value_exp,
                "field_value_model: the field must use the value_exp transform");
    opts_ = f_->parameters().front().options();
  }
  int k() const override { return f_->options().k; }
  c10::Device device() const override { return opts_.device(); }
  torch::Tensor cost_to_go(const torch::Tensor& XI, double t) const override {
    auto tt = torch::full({XI.size(0), 1}, t, opts_);
    return f_->neg_log(XI.to(opts_), tt).to(XI.options().dtype(torch::kFloat64));
  }
  std::string describe() const override { return "in-memory PINN field (neg_log)"; }

 private:
  mutable models::PinnField f_;
  torch::TensorOptions opts_;
};

class RiccatiValueModel : public ValueModel {
 public:
  RiccatiValueModel(std::vector<reference::ScalarRiccati> f, double T) : f_(std::move(f)), T_(T) {}
  int k() const override { return int(f_.size()); }
  torch::Tensor cost_to_go(const torch::Tensor& XI, double t) const override {
    std::vector<double> P, q;
    for (const auto& r : f_) {
      auto s = r.at_horizon(T_ - t);
      P.push_back(s.P);
      q.push_back(s.q);
    }
    auto Pt = torch::tensor(P, torch::kFloat64).view({1, -1}).to(XI.options());
    double qs = 0.0;
    for (double v : q) qs += v;
    return (0.5 * Pt * XI * XI).sum(1, true) + qs;
  }
  std::string describe() const override { return "exact reduced Riccati value"; }

 private:
  std::vector<reference::ScalarRiccati> f_;
  double T_;
};

}  // namespace

std::shared_ptr<ValueModel> load_value_model(const std::string& path, int expected_k, const std::string& where,
                                             c10::Device device) {
  if (!std::filesystem::is_regular_file(path)) throw_input(where, "cannot open model file \"" + path + "\"");
  torch::jit::Module m;
  torch::jit::setGraphExecutorOptimize(false);  // see ScriptValueModel::cost_to_go
  try {
    m = torch::jit::load(path, device);
  } catch (const c10::Error& e) {
    throw_input(where, "\"" + path + "\" is not a loadable TorchScript model: " + e.what_without_backtrace());
  }
  int k = expected_k;
  if (m.hasattr("k")) {
    k = int(m.attr("k").toInt());
    if (expected_k > 0 && k != expected_k)
      throw_input(where, "\"" + path + "\" takes k = " + std::to_string(k) + " features, the config's features give " +
                             std::to_string(expected_k));
  }
  if (k <= 0) throw_input(where, "\"" + path + "\" has no 'k' attribute and no feature count was given");
  // pirl exports define neg_log for every transform, but only value_exp's is
  // V; an identity-output model learned φ itself.
  bool neg_log = m.find_method("neg_log").has_value();
  if (m.hasattr("output")) {
    const std::string out = m.attr("output").toStringRef();
    using models::OutputTransform;
    const auto transform = parse_enum<OutputTransform>(out);
    if (!transform || *transform == OutputTransform::safety_linear)
      throw_input(where, "\"" + path + "\" is a " + out + " model; control needs a value model (phi = exp(-V))");
    neg_log = neg_log && *transform == OutputTransform::value_exp;
  }
  torch::ScalarType dtype = torch::kFloat64;
  for (const auto& p : m.parameters()) {
    dtype = p.scalar_type();
    break;
  }
  return std::make_shared<ScriptValueModel>(std::move(m), path, k, neg_log, dtype, device);
}

std::shared_ptr<ValueModel> field_value_model(models::PinnField field) {
  return std::make_shared<FieldValueModel>(std::move(field));
}

std::shared_ptr<ValueModel> riccati_value_model(const reference::ReducedRiccati& riccati, double T) {
  return std::make_shared<RiccatiValueModel>(riccati.features(), T);
}

}  // namespace pirl::control
