#include "models/exported_pinn.hpp"

#include <fstream>

#include "core/error.hpp"

namespace pirl::models {

namespace {

std::string first_line(const std::string& s) {
  auto p = s.find('\n');
  return p == std::string::npos ? s : s.substr(0, p);
}

}  // namespace

void check_exported_file(const std::string& path) {
  std::ifstream probe(path, std::ios::binary);
  if (!probe) throw InputError(path + ": cannot open model file");
  if (probe.peek() == std::ifstream::traits_type::eof())
    throw InputError(path + ": file is empty (expected a TorchScript model.pt from pirl train)");
}

ExportedPinn load_exported_pinn(const std::string& path, const c10::Device& device) {
  ExportedPinn m;
  m.path = path;
  try {
    m.module = torch::jit::load(path, device);
  } catch (const c10::Error& e) {
    throw InputError(path + ": not a loadable TorchScript model: " + first_line(e.what_without_backtrace()));
  } catch (const std::exception& e) {
    throw InputError(path + ": not a loadable TorchScript model: " + first_line(e.what()));
  }
  // attr() on a missing attribute throws a non-c10 error; ask first.
  auto& mod = m.module;
  if (!mod.hasattr("k") || !mod.hasattr("output") || !mod.attr("k").isInt() || !mod.attr("output").isString())
    throw InputError(path + ": not a pirl PINN export (no int 'k' / string 'output' attributes)");
  m.k = mod.attr("k").toInt();
  const std::string output = mod.attr("output").toStringRef();
  if (m.k < 1 || m.k > 4096) throw InputError(path + ": attribute k = " + std::to_string(m.k) + " is not a feature count");
  const auto transform = parse_enum<OutputTransform>(output);
  if (!transform) throw InputError(path + ": attribute output = \"" + output + "\" is not a pirl output transform");
  m.output = *transform;
  return m;
}

Prediction predict(ExportedPinn& m, const torch::Tensor& X, const c10::Device& device) {
  torch::NoGradGuard g;
  const int64_t rows = X.size(0), k = m.k;
  auto Xd = X.to(device);
  auto xi = Xd.narrow(1, 0, k), t = Xd.narrow(1, k, 1);
  Prediction p;
  try {
    p.value = m.module.forward({xi, t}).toTensor().to(torch::kCPU, torch::kFloat64).contiguous();
    if (m.output == OutputTransform::value_exp)
      p.V = m.module.get_method("neg_log")({xi, t}).toTensor().to(torch::kCPU, torch::kFloat64).contiguous();
  } catch (const c10::Error& e) {
    throw InputError(m.path + ": the model does not evaluate forward(xi, t): " +
                     first_line(e.what_without_backtrace()));
  }
  const auto& u = p.value;
  if (u.dim() != 2 || u.size(0) != rows || u.size(1) != 1 || (p.V.defined() && p.V.sizes() != u.sizes()))
    throw InputError(m.path + ": forward(xi, t) returned shape " + c10::str(u.sizes()) + ", expected [" +
                     std::to_string(rows) + ", 1]");
  return p;
}

}  // namespace pirl::models
