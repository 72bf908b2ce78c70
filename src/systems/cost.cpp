#include "systems/cost.hpp"

#include <cmath>
#include <map>
#include <sstream>

#include <torch/script.h>
#include <torch/torch.h>

#include "core/device.hpp"
#include "core/error.hpp"
#include "systems/user_module.hpp"

namespace pirl::systems {

namespace {

// A parameter or buffer as a column-shaped matrix (1-D tensors become one column).
Eigen::MatrixXd to_matrix(const at::Tensor& t) { return tensor_to_matrix(t.dim() == 2 ? t : t.reshape({-1, 1})); }

void activate(Eigen::VectorXd& h, Activation act) {
  switch (act) {
    case Activation::tanh: h = h.array().tanh(); return;
    case Activation::sin: h = h.array().sin(); return;
    case Activation::softplus:  // log(1 + e^x), stable for large |x|
      for (Eigen::Index i = 0; i < h.size(); ++i) h[i] = std::max(h[i], 0.0) + std::log1p(std::exp(-std::abs(h[i])));
      return;
    case Activation::gelu:  // exact (torch.gelu's default)
      for (Eigen::Index i = 0; i < h.size(); ++i) h[i] = 0.5 * h[i] * (1.0 + std::erf(h[i] / std::sqrt(2.0)));
      return;
  }
}

}  // namespace

double DecoderNet::net(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  Eigen::VectorXd h = xi;
  for (size_t l = 0; l < W.size(); ++l) {
    h = W[l] * h + b[l];
    if (l + 1 < W.size()) activate(h, activation);
  }
  return h[0];
}

double DecoderNet::operator()(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  return net(xi.cwiseMax(clamp_lo()).cwiseMin(clamp_hi()));
}

DecoderNet DecoderNet::load(const std::string& path, int k, const std::string& where) {
  torch::jit::Module m;
  try {
    m = torch::jit::load(path, torch::kCPU);
  } catch (const c10::Error& e) {
    throw InputError(where + ": \"" + path + "\" is not a loadable TorchScript file: " + e.what_without_backtrace());
  }
  if (!m.find_method("decode"))
    throw InputError(where + ": \"" + path + "\" has no decode(xi) method (export it with pirl features)");
  DecoderNet d;
  d.path = path;
  const std::string activation = m.hasattr("activation") ? m.attr("activation").toStringRef() : std::string("tanh");
  const auto act = parse_enum<Activation>(activation);
  if (!act) throw InputError(where + ": \"" + path + "\" has the unknown activation \"" + activation + "\"");
  d.activation = *act;
  std::map<std::string, at::Tensor> params;
  for (const auto& p : m.named_parameters()) params[p.name] = p.value;
  for (int l = 0; params.count("DW" + std::to_string(l)); ++l) {
    d.W.push_back(to_matrix(params["DW" + std::to_string(l)]));
    if (!params.count("Db" + std::to_string(l)))
      throw InputError(where + ": \"" + path + "\" has DW" + std::to_string(l) + " but no Db" + std::to_string(l));
    d.b.push_back(to_matrix(params["Db" + std::to_string(l)]).col(0));
  }
  if (d.W.empty())
    throw InputError(where + ": \"" + path + "\" has no decoder layers DW0, Db0, ... (export it with pirl features)");
  for (size_t l = 0; l < d.W.size(); ++l)
    if (d.b[l].size() != d.W[l].rows() || (l > 0 && d.W[l].cols() != d.W[l - 1].rows()))
      throw InputError(where + ": \"" + path + "\": decoder layer " + std::to_string(l) + " has mismatched shapes");
  if (d.W.back().rows() != 1)
    throw InputError(where + ": \"" + path + "\": the decoder maps to " + std::to_string(d.W.back().rows()) +
                     " outputs, expected 1");
  if (k > 0 && d.k() != k)
    throw InputError(where + ": \"" + path + "\" decodes " + std::to_string(d.k()) + " features, the features give " +
                     std::to_string(k));
  for (const auto& bf : m.named_buffers()) {
    if (bf.name == "xi_lower") d.lower = to_matrix(bf.value).col(0);
    if (bf.name == "xi_upper") d.upper = to_matrix(bf.value).col(0);
  }
  if (d.lower.size() != d.k() || d.upper.size() != d.k() || !((d.upper - d.lower).array() > 0).all())
    throw InputError(where + ": \"" + path + "\" has no valid xi_lower / xi_upper buffers (the range of the "
                     "training states' features, which pirl features exports); the decoder's domain is unknown");
  // The TorchScript decode and the double-precision evaluator must agree.
  Eigen::VectorXd mid = 0.5 * (d.lower + d.upper);
  torch::NoGradGuard g;
  at::Tensor probe = torch::from_blob(mid.data(), {1, d.k()}, torch::kFloat64).clone();
  double ts = m.get_method("decode")({probe}).toTensor().to(torch::kFloat64).reshape({-1})[0].item<double>();
  double ours = d.net(mid);
  if (!(std::abs(ts - ours) <= 1e-4 * (1.0 + std::abs(ts))))
    throw InputError(where + ": \"" + path + "\": decode(xi) = " + std::to_string(ts) +
                     " at the box centre, but its layers DW*/Db* give " + std::to_string(ours) +
                     ": decode is not the plain MLP of those layers");
  return d;
}

FeatureCost::FeatureCost(CostSpec spec) : spec_(std::move(spec)) {
  if (spec_.kind == CostSpec::Kind::quadratic && spec_.terminal_weights.size() == 0)
    spec_.terminal_weights = spec_.weights;
  if (spec_.kind == CostSpec::Kind::decoder)
    decoder_ = std::make_shared<const DecoderNet>(DecoderNet::load(spec_.path, -1, "cost.path"));
  if (spec_.kind == CostSpec::Kind::module || spec_.terminal_module) user_ = UserModule::open(spec_.module, "module");
}

namespace {
// One state's value of a module method (Eigen callers: a handful of points).
double module_value(const UserModule& m, const std::string& method, const Eigen::Ref<const Eigen::VectorXd>& xi) {
  torch::NoGradGuard g;
  Eigen::VectorXd c = xi;
  at::Tensor r = m.call(method, torch::from_blob(c.data(), {1, c.size()}, torch::kFloat64).clone());
  return r.reshape({-1})[0].item<double>();
}
}  // namespace

int FeatureCost::dim() const {
  switch (spec_.kind) {
    case CostSpec::Kind::quadratic: return int(spec_.weights.size());
    case CostSpec::Kind::min_affine: return int(spec_.C.cols());
    case CostSpec::Kind::decoder: return decoder_->k();
    case CostSpec::Kind::module: return spec_.k;
  }
  return 0;
}

double FeatureCost::running(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  if (spec_.kind == CostSpec::Kind::quadratic) return spec_.weights.dot(xi.cwiseAbs2());
  if (spec_.kind == CostSpec::Kind::decoder) return (*decoder_)(xi);
  if (spec_.kind == CostSpec::Kind::module) return module_value(*user_, spec_.running_method, xi);
  return (spec_.C * xi + spec_.d).minCoeff();
}

double FeatureCost::terminal(const Eigen::Ref<const Eigen::VectorXd>& xi) const {
  if (spec_.terminal_module) return module_value(*user_, "terminal_cost", xi);
  if (spec_.kind == CostSpec::Kind::quadratic) return spec_.terminal_weights.dot(xi.cwiseAbs2());
  return running(xi);  // min_affine: the barrier; decoder: the learned c(x) serves as both
}

namespace {
// Row-wise evaluation of a decoder cost (network-independent coefficients:
// evaluated once per point set, so plain loops suffice).
at::Tensor decoder_torch(const DecoderNet& d, const at::Tensor& XI) {
  const Eigen::MatrixXd X = tensor_to_matrix(XI);
  Eigen::VectorXd out(X.rows());
  for (Eigen::Index r = 0; r < X.rows(); ++r) out[r] = d(X.row(r).transpose());
  return matrix_to_tensor(out, XI.options());
}
}  // namespace

static at::Tensor to_tensor(const Eigen::VectorXd& v, const at::Tensor& like) {
  return torch::tensor(std::vector<double>(v.data(), v.data() + v.size()), torch::kFloat64)
      .to(like.options());
}

at::Tensor FeatureCost::running_torch(const at::Tensor& XI) const {
  if (spec_.kind == CostSpec::Kind::decoder) return decoder_torch(*decoder_, XI);
  if (spec_.kind == CostSpec::Kind::module) return user_->call(spec_.running_method, XI).reshape({-1, 1});
  if (spec_.kind == CostSpec::Kind::quadratic)
    return (XI.pow(2) * to_tensor(spec_.weights, XI)).sum(1, /*keepdim=*/true);
  std::vector<double> c(size_t(spec_.C.size()));
  for (int j = 0; j < spec_.C.rows(); ++j)
    for (int i = 0; i < spec_.C.cols(); ++i) c[size_t(j * spec_.C.cols() + i)] = spec_.C(j, i);
  auto C = torch::tensor(c, torch::kFloat64).view({spec_.C.rows(), spec_.C.cols()}).to(XI.options());
  auto affine = torch::mm(XI, C.t()) + to_tensor(spec_.d, XI);
  return std::get<0>(affine.min(1, /*keepdim=*/true));
}

at::Tensor FeatureCost::terminal_torch(const at::Tensor& XI) const {
  if (spec_.terminal_module) return user_->call("terminal_cost", XI).reshape({-1, 1});
  if (spec_.kind == CostSpec::Kind::quadratic)
    return (XI.pow(2) * to_tensor(spec_.terminal_weights, XI)).sum(1, true);
  return running_torch(XI);  // min_affine and decoder: as running
}

namespace {
// Feature-major lanes (xi[i * lanes + l]) as a (lanes×k) tensor, and back.
at::Tensor lanes_tensor(const double* x, int rows, int lanes) {
  return torch::from_blob(const_cast<double*>(x), {rows, lanes}, torch::kFloat64).t().contiguous();
}
void lanes_out(const at::Tensor& r, int lanes, double* out) {
  at::Tensor c = r.reshape({-1}).to(torch::kCPU, torch::kFloat64).contiguous();
  std::copy(c.data_ptr<double>(), c.data_ptr<double>() + lanes, out);
}
}  // namespace

void FeatureCost::running_lanes(const double* xi, int lanes, double* out) const {
  torch::NoGradGuard g;
  const int k = dim();
  if (spec_.kind == CostSpec::Kind::module) return lanes_out(running_torch(lanes_tensor(xi, k, lanes)), lanes, out);
  Eigen::VectorXd x(k);
  for (int l = 0; l < lanes; ++l) {
    for (int i = 0; i < k; ++i) x[i] = xi[i * lanes + l];
    out[l] = running(x);
  }
}

void FeatureCost::terminal_lanes(const double* xi, int lanes, double* out) const {
  torch::NoGradGuard g;
  const int k = dim();
  if (spec_.terminal_module) return lanes_out(terminal_torch(lanes_tensor(xi, k, lanes)), lanes, out);
  Eigen::VectorXd x(k);
  for (int l = 0; l < lanes; ++l) {
    for (int i = 0; i < k; ++i) x[i] = xi[i * lanes + l];
    out[l] = terminal(x);
  }
}

std::string FeatureCost::describe() const {
  std::ostringstream s;
  if (spec_.kind == CostSpec::Kind::quadratic) {
    s << "r(xi) = sum_i w_i xi_i^2, w = [" << spec_.weights.transpose() << "]";
  } else if (spec_.kind == CostSpec::Kind::decoder) {
    s << "r(xi) = learned decoder of " << decoder_->path << " (" << decoder_->W.size() << " layers, "
      << enum_name(decoder_->activation) << "), fitted on xi in [" << decoder_->lower.transpose() << "] .. ["
      << decoder_->upper.transpose() << "]";
  } else if (spec_.kind == CostSpec::Kind::module) {
    s << "r(xi) = " << spec_.running_method << "(xi) of " << spec_.module;
  } else {
    s << "r(xi) = min_j (C_j . xi + d_j), " << spec_.C.rows() << " pieces";
  }
  if (spec_.terminal_module) s << "; r_T(xi) = terminal_cost(xi) of " << spec_.module;
  return s.str();
}

}  // namespace pirl::systems
