#include "models/autoencoder.hpp"

#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/script.h>

#include "core/atomic_file.hpp"

namespace pirl::models {

FeatureAutoencoderImpl::FeatureAutoencoderImpl(const AutoencoderOptions& o) : options_(o) {
  TORCH_CHECK(o.n >= 1 && o.k >= 1, "FeatureAutoencoder: n and k must be >= 1");
  TORCH_CHECK(int64_t(o.lower.size()) == o.n && int64_t(o.upper.size()) == o.n,
              "FeatureAutoencoder: the box needs n lower and n upper bounds");
  PinnOptions e;
  e.inputs = o.n;
  e.outputs = o.k;
  e.hidden = o.encoder;
  e.activation = o.activation;
  PinnOptions d;
  d.inputs = o.k;
  d.outputs = 1;
  d.hidden = o.decoder;
  d.activation = o.activation;
  c10::optional<at::Generator> gen;
  if (o.seed) gen = at::detail::createCPUGenerator(*o.seed);
  encoder_ = register_module("encoder", PinnMlp(e, gen));
  decoder_ = register_module("decoder", PinnMlp(d, gen));
  std::vector<double> c(size_t(o.n)), h(size_t(o.n));
  for (size_t j = 0; j < size_t(o.n); ++j) {
    TORCH_CHECK(o.upper[j] > o.lower[j], "FeatureAutoencoder: empty box in coordinate ", j);
    c[j] = 0.5 * (o.lower[j] + o.upper[j]);
    h[j] = 2.0 / (o.upper[j] - o.lower[j]);
  }
  centre_ = register_buffer("centre", torch::tensor(c, torch::kFloat64).view({1, -1}).to(torch::kFloat32));
  inv_half_ = register_buffer("inv_half", torch::tensor(h, torch::kFloat64).view({1, -1}).to(torch::kFloat32));
}

torch::Tensor FeatureAutoencoderImpl::normalise(const torch::Tensor& x) { return (x - centre_) * inv_half_; }

torch::Tensor FeatureAutoencoderImpl::encode(const torch::Tensor& x) { return encoder_->forward(normalise(x)); }

torch::Tensor FeatureAutoencoderImpl::decode(const torch::Tensor& xi) { return decoder_->forward(xi); }

namespace {

void mlp_source(std::ostringstream& src, torch::jit::Module& m, PinnMlp& net, const std::string& prefix,
                const std::string& act) {
  const auto& layers = net->layers();
  for (size_t l = 0; l < layers.size(); ++l) {
    const std::string w = prefix + "W" + std::to_string(l), b = prefix + "b" + std::to_string(l);
    m.register_parameter(w, layers[l]->weight.detach().to(torch::kCPU).clone(), false);
    m.register_parameter(b, layers[l]->bias.detach().to(torch::kCPU).clone(), false);
    const std::string lin = "torch.addmm(self." + b + ", h, self." + w + ".t())";
    if (l + 1 < layers.size())
      src << "    h = " << act << "(" << lin << ")\n";
    else
      src << "    return " << lin << "\n";
  }
}

}  // namespace

void export_encoder_torchscript(FeatureAutoencoder& ae, const std::string& path, const std::vector<double>& xi_lower,
                                const std::vector<double>& xi_upper) {
  torch::NoGradGuard no_grad;
  const auto& o = ae->options();
  TORCH_CHECK(xi_lower.size() == xi_upper.size() && (xi_lower.empty() || int64_t(xi_lower.size()) == o.k),
              "export_encoder_torchscript: xi_lower and xi_upper need k entries each");
  torch::jit::Module m("FeatureEncoder");
  auto buffers = ae->named_buffers();
  // Saved on the CPU whatever the training device (portable files).
  m.register_buffer("centre", buffers["centre"].detach().to(torch::kCPU).clone());
  m.register_buffer("inv_half", buffers["inv_half"].detach().to(torch::kCPU).clone());
  m.register_attribute("n", c10::IntType::get(), o.n);
  m.register_attribute("k", c10::IntType::get(), o.k);
  m.register_attribute("activation", c10::StringType::get(), std::string(enum_name(o.activation)));
  if (!xi_lower.empty()) {
    m.register_buffer("xi_lower", torch::tensor(xi_lower, torch::kFloat64));
    m.register_buffer("xi_upper", torch::tensor(xi_upper, torch::kFloat64));
  }
  const std::string act = activation_torchscript(o.activation);
  std::ostringstream src;
  src << "def forward(self, x: Tensor) -> Tensor:\n"
      << "    h = (x.to(self.centre.dtype) - self.centre) * self.inv_half\n";
  mlp_source(src, m, ae->encoder(), "E", act);
  src << "def decode(self, xi: Tensor) -> Tensor:\n"
      << "    h = xi.to(self.centre.dtype)\n";
  mlp_source(src, m, ae->decoder(), "D", act);
  m.define(src.str());
  auto tmp = temp_name_for(path);  // never a half-written encoder.pt
  m.save(tmp.string());
  commit_file(tmp, path);
}

}  // namespace pirl::models
