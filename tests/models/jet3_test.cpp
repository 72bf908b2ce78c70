// The third-order encoder jet (value, gradient, Hessian, gradient of M : ∇²u
// of a multi-output MLP) against nested autograd: values and parameter
// gradients, every activation, shape, input and output count and ISA.
#include <gtest/gtest.h>

#include <sstream>

#include "models/jet.hpp"
#include "models/pinn.hpp"

namespace pirl::models {
namespace {

double rel_err(const torch::Tensor& a, const torch::Tensor& b) {
  const double scale = b.abs().max().item<double>();
  const double diff = (a - b).abs().max().item<double>();
  return scale > 0 ? diff / scale : diff;
}

struct Case {
  std::vector<int64_t> hidden;
  std::string activation;
  int64_t d, K;
};

std::string describe(const Case& c) {
  std::ostringstream s;
  s << c.activation << " d=" << c.d << " K=" << c.K << " hidden=[";
  for (auto w : c.hidden) s << w << ",";
  s << "]";
  return s.str();
}

PinnMlp make_net(const Case& c, torch::Dtype dtype, uint64_t seed) {
  torch::manual_seed(seed);
  PinnOptions o;
  o.inputs = c.d;
  o.outputs = c.K;
  o.hidden = c.hidden;
  o.activation = *parse_enum<Activation>(c.activation);
  PinnMlp net(o);
  {
    torch::NoGradGuard g;
    for (auto& lin : net->layers()) {
      lin->weight.mul_(1.5);
      lin->bias.uniform_(-0.5, 0.5);
    }
  }
  net->to(dtype);
  return net;
}

// A nonlinear scalar functional of every output, so that the upstream
// gradients of all four differ from point to point.
torch::Tensor functional(const EncoderJet& j, uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  auto opt = j.value.options().requires_grad(false);
  auto c1 = torch::randn(j.value.sizes(), gen, opt), c2 = torch::randn(j.grad.sizes(), gen, opt);
  auto c3 = torch::randn(j.hess.sizes(), gen, opt), c4 = torch::randn(j.op_grad.sizes(), gen, opt);
  return (c1 * j.value).sum() + (c2 * j.grad).sum() + (c3 * j.hess).sum() + (c4 * j.op_grad).sum() +
         (j.op_grad.pow(2) * j.value.unsqueeze(2)).sum() + j.hess.pow(2).sum();
}

struct Comparison {
  double value = 0, grad = 0, hess = 0, op = 0, params = 0;
};

Comparison compare(const Case& c, torch::Dtype dtype, JetIsa isa, int64_t n_points, uint64_t seed) {
  PinnMlp net = make_net(c, dtype, seed);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 1000);
  const auto opt = torch::TensorOptions().dtype(dtype);
  auto z = torch::rand({n_points, c.d}, gen, opt) * 3.0 - 1.5;
  // A symmetric operator with off-diagonal entries (a correlated diffusion).
  auto R = torch::randn({c.d, c.d}, gen, opt);
  auto M = 0.5 * torch::mm(R, R.t()) + 0.1 * torch::eye(c.d, opt);
  auto params = net->parameters();
  const EncoderJet ref = mlp_jet3_autograd(net, z, M);
  auto gref = torch::autograd::grad({functional(ref, seed + 7)}, params);
  const EncoderJet jet = mlp_jet3_fused(net, z, M, isa);
  auto gjet = torch::autograd::grad({functional(jet, seed + 7)}, params);
  EXPECT_EQ(jet.value.sizes(), (std::vector<int64_t>{n_points, c.K}));
  EXPECT_EQ(jet.grad.sizes(), (std::vector<int64_t>{n_points, c.K, c.d}));
  EXPECT_EQ(jet.hess.sizes(), (std::vector<int64_t>{n_points, c.K, c.d, c.d}));
  EXPECT_EQ(jet.op_grad.sizes(), (std::vector<int64_t>{n_points, c.K, c.d}));
  EXPECT_EQ(ref.hess.sizes(), jet.hess.sizes());
  Comparison r;
  r.value = rel_err(jet.value, ref.value);
  r.grad = rel_err(jet.grad, ref.grad);
  r.hess = rel_err(jet.hess, ref.hess);
  r.op = rel_err(jet.op_grad, ref.op_grad);
  for (size_t i = 0; i < params.size(); ++i) r.params = std::max(r.params, rel_err(gjet[i], gref[i]));
  return r;
}

std::vector<JetIsa> isas() {
  std::vector<JetIsa> v;
  for (JetIsa i : {JetIsa::generic, JetIsa::avx2, JetIsa::avx512})
    if (jet_isa_available(i)) v.push_back(i);
  return v;
}

std::vector<Case> cases() {
  std::vector<Case> out;
  const std::vector<std::vector<int64_t>> shapes = {{16, 9, 5}, {7}, {12, 6}};
  const std::vector<std::pair<int64_t, int64_t>> dims = {{1, 1}, {2, 1}, {3, 2}, {5, 3}};
  for (const std::string act : {"tanh", "sin", "softplus"})
    for (const auto& [d, K] : dims)
      for (const auto& h : shapes) out.push_back({h, act, d, K});
  return out;
}

TEST(EncoderJet, Float64MatchesNestedAutogradToOneEMinus10) {
  uint64_t seed = 31;
  for (JetIsa isa : isas())
    for (const auto& c : cases()) {
      // 150 points: two full blocks and a padded one.
      const Comparison r = compare(c, torch::kDouble, isa, 150, seed++);
      SCOPED_TRACE(describe(c) + " isa=" + to_string(isa));
      EXPECT_LT(r.value, 1e-10);
      EXPECT_LT(r.grad, 1e-10);
      EXPECT_LT(r.hess, 1e-10);
      EXPECT_LT(r.op, 1e-10);
      EXPECT_LT(r.params, 1e-10);
    }
}

TEST(EncoderJet, Float32AgreesWithAutograd) {
  // The paper's five-layer encoder shape, three states, two features.
  const Case c{{16, 64, 128, 64, 16}, "tanh", 3, 2};
  const Comparison r = compare(c, torch::kFloat, JetIsa::automatic, 300, 5);
  EXPECT_LT(r.value, 1e-5);
  EXPECT_LT(r.grad, 1e-5);
  EXPECT_LT(r.hess, 1e-4);
  EXPECT_LT(r.op, 1e-4);
  EXPECT_LT(r.params, 1e-3);
}

TEST(EncoderJet, SupportNamesWhatIsMissing) {
  PinnOptions o;
  o.inputs = 3;
  o.outputs = 2;
  std::string why;
  EXPECT_TRUE(jet3_supports(o, &why)) << why;
  o.inputs = 9;
  EXPECT_FALSE(jet3_supports(o, &why));
  EXPECT_NE(why.find("9 inputs"), std::string::npos) << why;
  o.inputs = 3;
  o.activation = Activation::gelu;
  EXPECT_FALSE(jet3_supports(o, &why));
  EXPECT_NE(why.find("gelu"), std::string::npos) << why;
}

// The jets reuse a thread's idle workspaces (jet.cpp, workspace()): the
// results must be the bits of a first, freshly allocated evaluation, and a
// workspace that a live graph still holds must not be handed out again (A's
// backward below reads A's streams, not those of B, evaluated at other
// points in between).
TEST(EncoderJet, ReusedWorkspacesGiveTheBitsOfFreshOnesAndSpareLiveGraphs) {
  const Case c{{16, 64, 128, 64, 16}, "tanh", 3, 2};
  PinnMlp net = make_net(c, torch::kDouble, 3);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(4);
  const auto opt = torch::TensorOptions().dtype(torch::kDouble);
  const auto za = torch::rand({300, 3}, gen, opt), zb = torch::rand({300, 3}, gen, opt),
             zsmall = torch::rand({70, 3}, gen, opt);
  const auto M = torch::eye(3, opt) * 0.5;
  const auto params = net->parameters();
  // The outputs, detached so that the evaluation's graph (and with it the
  // workspace) is released on return, and the parameter gradients.
  auto run = [&](const torch::Tensor& z) {
    const EncoderJet j = mlp_jet3_fused(net, z, M);
    auto g = torch::autograd::grad({functional(j, 9)}, params);
    return std::make_pair(std::vector<torch::Tensor>{j.value.detach(), j.grad.detach(), j.hess.detach(),
                                                     j.op_grad.detach()},
                          g);
  };
  auto same = [](const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
    bool eq = a.size() == b.size();
    for (size_t i = 0; eq && i < a.size(); ++i) eq = torch::equal(a[i], b[i]);
    return eq;
  };
  const auto [ja0, ga0] = run(za);
  const auto [jb0, gb0] = run(zb);
  ASSERT_FALSE(same(ga0, gb0));
  for (int rep = 0; rep < 3; ++rep) {
    const auto [ja, ga] = run(za);
    EXPECT_TRUE(same(ja, ja0)) << rep;
    EXPECT_TRUE(same(ga, ga0)) << rep;
    run(zsmall);  // another size in between
  }
  // Two graphs alive at once: A's, then B's evaluated before A's backward.
  const EncoderJet live_a = mlp_jet3_fused(net, za, M);
  const EncoderJet live_b = mlp_jet3_fused(net, zb, M);
  const auto gb = torch::autograd::grad({functional(live_b, 9)}, params);
  const auto ga = torch::autograd::grad({functional(live_a, 9)}, params);
  EXPECT_TRUE(same(ga, ga0));
  EXPECT_TRUE(same(gb, gb0));
}

TEST(EncoderJet, RejectsPointsThatRequireGrad) {
  PinnMlp net = make_net({{8}, "tanh", 3, 2}, torch::kDouble, 1);
  auto z = torch::rand({10, 3}, torch::kDouble).requires_grad_(true);
  EXPECT_THROW(mlp_jet3_fused(net, z, torch::eye(3, torch::kDouble)), c10::Error);
}

}  // namespace
}  // namespace pirl::models
