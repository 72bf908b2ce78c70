#include "models/field.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

#include <torch/script.h>

#include "core/atomic_file.hpp"
#include "core/error.hpp"
#include "core/rng.hpp"
#include "core/rng_streams.hpp"

#if __has_include("models/jet.hpp")
#include "models/jet.hpp"
#define PIRL_HAVE_FUSED_JET 1
#else
#define PIRL_HAVE_FUSED_JET 0
#endif

namespace pirl::models {

bool fused_jet_available() { return PIRL_HAVE_FUSED_JET != 0; }

JetFunction jet_function(Derivatives derivatives, const PinnOptions& net, int64_t q, std::ostream* log,
                         c10::Device device) {
#if PIRL_HAVE_FUSED_JET
  if (resolve_derivatives(net, q, derivatives, log, device) == DerivativePath::jet)
    return [](PinnMlp& m, const torch::Tensor& z, int64_t qq, const torch::Tensor& w, const torch::Tensor& b) {
      return mlp_jet_fused(m, z, qq, JetIsa::automatic, w, b);
    };
  return mlp_jet_autograd;
#else
  (void)net, (void)q, (void)log, (void)device;
  if (derivatives != Derivatives::jet) return mlp_jet_autograd;
  throw pirl::InputError("train.derivatives: \"jet\" needs the fused jet (models/jet.hpp), not built in this version");
#endif
}

PinnFieldImpl::PinnFieldImpl(FieldOptions options) : options_(std::move(options)) {
  const int64_t d = options_.k + 1;
  TORCH_CHECK(options_.k >= 1, "PinnField: k must be >= 1");
  options_.net.inputs = d;
  net_ = register_module("net", PinnMlp(options_.net));
  {
    torch::NoGradGuard g;
    const auto& layers = net_->layers();
    for (size_t l = 0; l < layers.size(); ++l) {
      auto& w = layers[l]->weight;
      const double fan_out = double(w.size(0)), fan_in = double(w.size(1));
      RandomStream rs(options_.seed, streams::kPinnInit + l);
      std::vector<double> v(size_t(w.numel()));
      if (options_.net.init == Init::glorot_normal) {
        const double sd = std::sqrt(2.0 / (fan_in + fan_out));
        for (auto& x : v) x = sd * rs.normal();
      } else {
        const double a = std::sqrt(6.0 / (fan_in + fan_out));
        for (auto& x : v) x = a * (2.0 * rs.uniform() - 1.0);
      }
      w.copy_(torch::tensor(v, torch::kFloat64).view(w.sizes()));
      layers[l]->bias.zero_();
    }
  }
  std::vector<double> lo(size_t(d), -1.0), sc(size_t(d), 1.0);
  if (!options_.lower.empty()) {
    TORCH_CHECK(int64_t(options_.lower.size()) == d && int64_t(options_.upper.size()) == d,
                "PinnField: normalisation box needs k + 1 bounds");
    for (size_t j = 0; j < size_t(d); ++j) {
      TORCH_CHECK(options_.upper[j] > options_.lower[j], "PinnField: empty normalisation interval");
      lo[j] = options_.lower[j];
      sc[j] = 2.0 / (options_.upper[j] - options_.lower[j]);
    }
  } else {
    // Identity map: z = (x + 1)·1 − 1.
  }
  lower_ = register_buffer("lower", torch::tensor(lo, torch::kFloat64).view({1, d}).to(torch::kFloat32));
  scale_ = register_buffer("scale", torch::tensor(sc, torch::kFloat64).view({1, d}).to(torch::kFloat32));
  if (options_.output == OutputTransform::value_exp && options_.terminal.kind == TerminalCost::Kind::quadratic)
    TORCH_CHECK(int(options_.terminal.weights.size()) == options_.k, "PinnField: terminal weights need k entries");
  if (options_.terminal.kind == TerminalCost::Kind::mlp) {
    const auto& tc = options_.terminal;
    TORCH_CHECK(!tc.mlp_weights.empty() && tc.mlp_weights.size() == tc.mlp_biases.size(),
                "PinnField: the mlp terminal cost needs one bias per weight matrix");
    TORCH_CHECK(tc.mlp_weights.front().size(1) == options_.k && tc.mlp_weights.back().size(0) == 1,
                "PinnField: the mlp terminal cost must map k features to one value");
    TORCH_CHECK(int(tc.mlp_lower.size()) == options_.k && int(tc.mlp_upper.size()) == options_.k,
                "PinnField: the mlp terminal cost needs a clamping box of k bounds");
    for (size_t l = 0; l < tc.mlp_weights.size(); ++l) {
      term_W_.push_back(register_buffer("tW" + std::to_string(l),
                                        tc.mlp_weights[l].detach().to(torch::kCPU, torch::kFloat32).clone()));
      term_b_.push_back(register_buffer("tb" + std::to_string(l),
                                        tc.mlp_biases[l].detach().to(torch::kCPU, torch::kFloat32).reshape({1, -1}).clone()));
    }
    term_lo_ = register_buffer("t_lo", torch::tensor(tc.mlp_lower, torch::kFloat64).view({1, -1}).to(torch::kFloat32));
    term_hi_ = register_buffer("t_hi", torch::tensor(tc.mlp_upper, torch::kFloat64).view({1, -1}).to(torch::kFloat32));
  }
}

namespace {

// An activation's value and first two derivatives at z.
void activation_jet(Activation act, const torch::Tensor& z, torch::Tensor& a, torch::Tensor& a1, torch::Tensor& a2) {
  switch (act) {
    case Activation::tanh:
      a = torch::tanh(z);
      a1 = 1.0 - a * a;
      a2 = -2.0 * a * a1;
      return;
    case Activation::sin:
      a = torch::sin(z);
      a1 = torch::cos(z);
      a2 = -a;
      return;
    case Activation::softplus:
      a = torch::softplus(z);
      a1 = torch::sigmoid(z);
      a2 = a1 * (1.0 - a1);
      return;
    case Activation::gelu: {  // exact: z Φ(z)
      auto phi = torch::exp(-0.5 * z * z) / std::sqrt(2.0 * M_PI);
      auto Phi = 0.5 * (1.0 + torch::erf(z / std::sqrt(2.0)));
      a = z * Phi;
      a1 = Phi + z * phi;
      a2 = phi * (2.0 - z * z);
      return;
    }
  }
}

}  // namespace

torch::Tensor PinnFieldImpl::normalise(const torch::Tensor& xi, const torch::Tensor& t) const {
  return (torch::cat({xi, t.reshape({-1, 1})}, 1) - lower_) * scale_ - 1.0;
}

void PinnFieldImpl::terminal_jet(const torch::Tensor& xi, torch::Tensor& r, torch::Tensor& r_x,
                                 torch::Tensor& r_xx) const {
  const auto& tc = options_.terminal;
  auto opts = xi.options();
  switch (tc.kind) {
    case TerminalCost::Kind::none:
      r = torch::zeros({xi.size(0), 1}, opts);
      r_x = torch::zeros_like(xi);
      r_xx = torch::zeros_like(xi);
      return;
    case TerminalCost::Kind::quadratic: {
      auto w = torch::tensor(tc.weights, torch::kFloat64).to(opts).view({1, -1});
      r = (xi * xi * w).sum(1, true);
      r_x = 2.0 * w * xi;
      r_xx = (2.0 * w).expand_as(xi);
      return;
    }
    case TerminalCost::Kind::min_affine: {
      std::vector<double> c;
      for (const auto& row : tc.C) c.insert(c.end(), row.begin(), row.end());
      auto C = torch::tensor(c, torch::kFloat64).to(opts).view({int64_t(tc.C.size()), -1});
      auto dd = torch::tensor(tc.d, torch::kFloat64).to(opts).view({1, -1});
      auto pieces = torch::mm(xi, C.t()) + dd;
      auto mn = pieces.min(1, true);
      r = std::get<0>(mn);
      r_x = C.index_select(0, std::get<1>(mn).view({-1}));
      r_xx = torch::zeros_like(xi);
      return;
    }
    case TerminalCost::Kind::module: {
      // r_T, ∇r_T and diag ∇²r_T by autograd through the user's method.
      torch::AutoGradMode on(true);
      auto x = xi.detach().to(torch::kFloat64).requires_grad_(true);
      auto rv = tc.module->get_method("terminal_cost")({x}).toTensor().reshape({-1, 1});
      auto g = torch::autograd::grad({rv.sum()}, {x}, {}, true, true, true)[0];
      if (!g.defined()) g = torch::zeros_like(x);
      std::vector<torch::Tensor> cols;
      for (int64_t i = 0; i < x.size(1); ++i) {
        auto h = g.requires_grad() ? torch::autograd::grad({g.select(1, i).sum()}, {x}, {}, true, false, true)[0]
                                   : torch::Tensor();
        cols.push_back(h.defined() ? h.select(1, i) : torch::zeros({x.size(0)}, x.options()));
      }
      r = rv.detach().to(opts);
      r_x = g.detach().to(opts);
      r_xx = torch::stack(cols, 1).detach().to(opts);
      return;
    }
    case TerminalCost::Kind::mlp: {
      // Forward-mode jet through the decoder, one stream per feature
      // direction (k×N×width); a clamped coordinate has zero derivatives.
      torch::NoGradGuard ng;
      auto lo = term_lo_.to(opts), hi = term_hi_.to(opts);
      auto x = xi.detach();
      auto inside = ((x >= lo) & (x <= hi)).to(opts.dtype());
      torch::Tensor h = torch::max(torch::min(x, hi), lo);
      const int64_t N = x.size(0), k = x.size(1);
      torch::Tensor dh = torch::eye(k, opts).unsqueeze(1) * inside.unsqueeze(0);  // (k×N×k)
      torch::Tensor d2h = torch::zeros_like(dh);
      for (size_t l = 0; l < term_W_.size(); ++l) {
        auto Wt = term_W_[l].to(opts).t();
        auto z = torch::addmm(term_b_[l].to(opts), h, Wt);
        auto dz = torch::matmul(dh, Wt), d2z = torch::matmul(d2h, Wt);
        if (l + 1 == term_W_.size()) {
          r = z;
          r_x = dz.reshape({k, N}).t().contiguous();
          r_xx = d2z.reshape({k, N}).t().contiguous();
          return;
        }
        torch::Tensor a, a1, a2;
        activation_jet(tc.mlp_activation, z, a, a1, a2);
        h = a;
        dh = a1 * dz;
        d2h = a1 * d2z + a2 * dz * dz;
      }
      return;
    }
  }
}

torch::Tensor PinnFieldImpl::neg_log(const torch::Tensor& xi, const torch::Tensor& t) {
  TORCH_CHECK(options_.output == OutputTransform::value_exp, "PinnField::neg_log needs the value_exp transform");
  auto tt = t.reshape({-1, 1});
  auto n = net_->forward(normalise(xi, tt));
  torch::Tensor r, rx, rxx;
  terminal_jet(xi, r, rx, rxx);
  return r + (options_.T - tt) * n;
}

torch::Tensor PinnFieldImpl::forward(const torch::Tensor& xi, const torch::Tensor& t) {
  auto tt = t.reshape({-1, 1});
  switch (options_.output) {
    case OutputTransform::identity: return net_->forward(normalise(xi, tt));
    case OutputTransform::value_exp: return torch::exp(-neg_log(xi, tt));
    case OutputTransform::safety_linear: return 1.0 - tt * net_->forward(normalise(xi, tt));
  }
  return {};
}

FieldJet PinnFieldImpl::jet(const torch::Tensor& xi, const torch::Tensor& t, const JetFunction& fn) {
  const int64_t k = options_.k;
  auto tt = t.reshape({-1, 1});
  MlpJet m = fn(net_, normalise(xi, tt).detach(), k, {}, {});
  auto s = scale_.to(m.grad.dtype());
  auto s_x = s.narrow(1, 0, k);
  // Chain rule through the affine normalisation z_j = (x_j − lo_j)·s_j − 1.
  torch::Tensor n = m.value;
  torch::Tensor n_x = m.grad.narrow(1, 0, k) * s_x;
  torch::Tensor n_t = m.grad.narrow(1, k, 1) * s.narrow(1, k, 1);
  torch::Tensor n_xx = m.hess_diag * (s_x * s_x);
  FieldJet j;
  switch (options_.output) {
    case OutputTransform::identity:
      j.u = n, j.u_t = n_t, j.u_x = n_x, j.u_xx = n_xx;
      break;
    case OutputTransform::safety_linear:
      j.u = 1.0 - tt * n;
      j.u_t = -n - tt * n_t;
      j.u_x = -tt * n_x;
      j.u_xx = -tt * n_xx;
      break;
    case OutputTransform::value_exp: {
      torch::Tensor r, r_x, r_xx;
      terminal_jet(xi, r, r_x, r_xx);
      auto tau = options_.T - tt;
      j.g = r + tau * n;
      j.g_t = -n + tau * n_t;
      j.g_x = r_x + tau * n_x;
      j.g_xx = r_xx + tau * n_xx;
      j.u = torch::exp(-j.g);
      j.u_t = -j.u * j.g_t;
      j.u_x = -j.u * j.g_x;
      j.u_xx = j.u * (j.g_x * j.g_x - j.g_xx);
      break;
    }
  }
  return j;
}

FieldJet PinnFieldImpl::jet(const torch::Tensor& xi, const torch::Tensor& t, const JetFunction& fn,
                            const FieldGenerator& L) {
  const int64_t k = options_.k, n_pts = xi.size(0);
  TORCH_CHECK(L.drift.dim() == 2 && L.drift.size(0) == n_pts && L.drift.size(1) == k && L.alpha.dim() == 2 &&
                  L.alpha.size(0) == n_pts && L.alpha.size(1) == k,
              "PinnField::jet: the generator's drift and alpha must be N x k");
  auto tt = t.reshape({-1, 1});
  auto a = L.alpha.detach().to(xi.dtype()), dr = L.drift.detach().to(xi.dtype());
  auto s = scale_.to(xi.dtype());
  auto s_x = s.narrow(1, 0, k), s_t = s.narrow(1, k, 1);
  // L in the MLP's normalised inputs z_j = (x_j − lo_j)·s_j − 1: ∂/∂ξ_j =
  // s_j ∂/∂z_j, ∂²/∂ξ_j² = s_j² ∂²/∂z_j², ∂/∂t = s_t ∂/∂z_t.
  auto w = 0.5 * a * (s_x * s_x);
  auto b = torch::cat({dr * s_x, (L.time * s_t).expand({n_pts, 1})}, 1);
  MlpJet m = fn(net_, normalise(xi, tt).detach(), k, w, b);
  torch::Tensor n = m.value, n_x = m.grad * s_x, Ln = m.generator;
  FieldJet j;
  switch (options_.output) {
    case OutputTransform::identity:
      j.u = n, j.u_x = n_x, j.u_gen = Ln;
      break;
    case OutputTransform::safety_linear:
      // u = 1 − t n: L u = −time·n − t L n.
      j.u = 1.0 - tt * n;
      j.u_x = -tt * n_x;
      j.u_gen = -L.time * n - tt * Ln;
      break;
    case OutputTransform::value_exp: {
      // g = r_T(ξ) + τ n with τ = T − t: L g = −time·n + L r_T + τ L n; and
      // u = exp(−g): L u = u (½ Σ α g_x² − L g).
      torch::Tensor r, r_x, r_xx;
      terminal_jet(xi, r, r_x, r_xx);
      auto tau = options_.T - tt;
      j.g = r + tau * n;
      j.g_x = r_x + tau * n_x;
      j.g_gen = -L.time * n + (dr * r_x).sum(1, true) + 0.5 * (a * r_xx).sum(1, true) + tau * Ln;
      j.u = torch::exp(-j.g);
      j.u_x = -j.u * j.g_x;
      j.u_gen = j.u * (0.5 * (a * j.g_x * j.g_x).sum(1, true) - j.g_gen);
      break;
    }
  }
  return j;
}

// ---------------------------------------------------------------- export

namespace {

}  // namespace

void export_torchscript(PinnField& field, const std::string& path) {
  const auto& o = field->options();
  const auto& layers = field->net()->layers();
  torch::NoGradGuard no_grad;
  // The file is portable: its tensors are saved on the CPU whatever the
  // run's device (torch.jit.load(path, map_location) moves them).
  torch::jit::Module m("PinnField");
  for (size_t l = 0; l < layers.size(); ++l) {
    m.register_parameter("W" + std::to_string(l), layers[l]->weight.detach().to(torch::kCPU).clone(), false);
    m.register_parameter("b" + std::to_string(l), layers[l]->bias.detach().to(torch::kCPU).clone(), false);
  }
  auto dtype = layers[0]->weight.scalar_type();
  auto topt = torch::TensorOptions().dtype(dtype);
  m.register_buffer("lower", field->named_buffers()["lower"].detach().to(torch::kCPU, dtype).clone());
  m.register_buffer("scale", field->named_buffers()["scale"].detach().to(torch::kCPU, dtype).clone());
  m.register_attribute("T", c10::FloatType::get(), o.T);
  m.register_attribute("k", c10::IntType::get(), int64_t(o.k));
  m.register_attribute("output", c10::StringType::get(), std::string(enum_name(o.output)));

  std::ostringstream src;
  const std::string act = activation_torchscript(o.net.activation);
  src << "def raw(self, xi: Tensor, t: Tensor) -> Tensor:\n"
      << "    t = t.to(self.lower.dtype).reshape([-1, 1])\n"
      << "    h = (torch.cat([xi.to(self.lower.dtype), t], 1) - self.lower) * self.scale - 1.0\n";
  for (size_t l = 0; l < layers.size(); ++l) {
    std::string lin = "torch.addmm(self.b" + std::to_string(l) + ", h, self.W" + std::to_string(l) + ".t())";
    if (l + 1 < layers.size())
      src << "    h = " << act << "(" << lin << ")\n";
    else
      src << "    return " << lin << "\n";
  }
  // r_T(ξ) for the value transform.
  src << "def terminal(self, xi: Tensor) -> Tensor:\n";
  switch (o.terminal.kind) {
    case TerminalCost::Kind::none:
      src << "    return torch.zeros([xi.size(0), 1], dtype=self.lower.dtype, device=xi.device)\n";
      break;
    case TerminalCost::Kind::quadratic:
      m.register_buffer("wT", torch::tensor(o.terminal.weights, torch::kFloat64).to(topt).view({1, -1}));
      src << "    x = xi.to(self.lower.dtype)\n    return (x * x * self.wT).sum(1, keepdim=True)\n";
      break;
    case TerminalCost::Kind::min_affine: {
      std::vector<double> c;
      for (const auto& row : o.terminal.C) c.insert(c.end(), row.begin(), row.end());
      m.register_buffer("C", torch::tensor(c, torch::kFloat64).to(topt).view({int64_t(o.terminal.C.size()), -1}));
      m.register_buffer("d", torch::tensor(o.terminal.d, torch::kFloat64).to(topt).view({1, -1}));
      src << "    x = xi.to(self.lower.dtype)\n"
          << "    return torch.min(torch.mm(x, self.C.t()) + self.d, 1, True)[0]\n";
      break;
    }
    case TerminalCost::Kind::module:
      m.register_module("problem", *o.terminal.module);
      src << "    x = xi.to(self.lower.dtype)\n"
          << "    return self.problem.terminal_cost(x).reshape([-1, 1]).to(self.lower.dtype)\n";
      break;
    case TerminalCost::Kind::mlp: {
      auto bufs = field->named_buffers();
      m.register_buffer("t_lo", bufs["t_lo"].detach().to(torch::kCPU, dtype).clone());
      m.register_buffer("t_hi", bufs["t_hi"].detach().to(torch::kCPU, dtype).clone());
      src << "    h = torch.max(torch.min(xi.to(self.lower.dtype), self.t_hi), self.t_lo)\n";
      const std::string tact = activation_torchscript(o.terminal.mlp_activation);
      for (size_t l = 0; l < o.terminal.mlp_weights.size(); ++l) {
        const std::string w = "tW" + std::to_string(l), b = "tb" + std::to_string(l);
        m.register_buffer(w, bufs[w].detach().to(torch::kCPU, dtype).clone());
        m.register_buffer(b, bufs[b].detach().to(torch::kCPU, dtype).clone());
        const std::string lin = "torch.addmm(self." + b + ", h, self." + w + ".t())";
        if (l + 1 < o.terminal.mlp_weights.size())
          src << "    h = " << tact << "(" << lin << ")\n";
        else
          src << "    return " << lin << "\n";
      }
      break;
    }
  }
  src << "def neg_log(self, xi: Tensor, t: Tensor) -> Tensor:\n"
      << "    tt = t.to(self.lower.dtype).reshape([-1, 1])\n"
      << "    return self.terminal(xi) + (self.T - tt) * self.raw(xi, t)\n";
  src << "def forward(self, xi: Tensor, t: Tensor) -> Tensor:\n";
  switch (o.output) {
    case OutputTransform::identity: src << "    return self.raw(xi, t)\n"; break;
    case OutputTransform::value_exp: src << "    return torch.exp(-self.neg_log(xi, t))\n"; break;
    case OutputTransform::safety_linear:
      src << "    tt = t.to(self.lower.dtype).reshape([-1, 1])\n"
          << "    return 1.0 - tt * self.raw(xi, t)\n";
      break;
  }
  m.define(src.str());
  auto tmp = temp_name_for(path);
  m.save(tmp.string());
  commit_file(tmp, path);
}

}  // namespace pirl::models
