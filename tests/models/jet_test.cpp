// The fused derivative jet against the nested-autograd reference: values,
// input derivatives, parameter gradients, a training run, and path selection.
#include <gtest/gtest.h>

#include <sstream>

#include "core/error.hpp"
#include "models/jet.hpp"
#include "models/pinn.hpp"

namespace pirl::models {
namespace {

// max |a - b| / max |b|: relative to the tensor's scale, so that entries that
// happen to be near zero do not dominate.
double rel_err(const torch::Tensor& a, const torch::Tensor& b) {
  double scale = b.abs().max().item<double>();
  double diff = (a - b).abs().max().item<double>();
  return scale > 0 ? diff / scale : diff;
}

struct NetCase {
  std::vector<int64_t> hidden;
  std::string activation;
  int64_t k;
};

std::string describe(const NetCase& c) {
  std::ostringstream s;
  s << c.activation << " k=" << c.k << " hidden=[";
  for (auto w : c.hidden) s << w << ",";
  s << "]";
  return s.str();
}

std::vector<NetCase> net_cases() {
  std::vector<NetCase> cases;
  // Widths that are not multiples of the register tiles on purpose. (No
  // hidden-free network: the autograd reference cannot differentiate its
  // constant gradient; LinearNetworkIsExact covers it.)
  const std::vector<std::vector<int64_t>> shapes = {{32, 32, 32}, {7, 5, 3}, {16}, {40, 9}};
  for (const std::string act : {"tanh", "sin", "softplus"})
    for (int64_t k = 1; k <= 3; ++k)
      for (const auto& h : shapes) cases.push_back({h, act, k});
  return cases;
}

PinnMlp make_net(const NetCase& c, torch::Dtype dtype, uint64_t seed) {
  torch::manual_seed(seed);
  PinnOptions o;
  o.inputs = c.k + 1;
  o.hidden = c.hidden;
  o.activation = *parse_enum<Activation>(c.activation);
  PinnMlp net(o);
  {
    // Non-zero biases and a wider weight scale than Glorot, so that every
    // term of the chain rule (and the far range of each activation) is hit.
    torch::NoGradGuard g;
    for (auto& lin : net->layers()) {
      lin->weight.mul_(1.5);
      lin->bias.uniform_(-0.5, 0.5);
    }
  }
  net->to(dtype);
  return net;
}

// A random scalar functional of all outputs, nonlinear so that the upstream
// gradients differ from point to point.
// The second-order output: the diagonal, the weighted sum or the generator.
const torch::Tensor& second(const MlpJet& j) {
  return j.hess_diag.defined() ? j.hess_diag : j.hess_weighted.defined() ? j.hess_weighted : j.generator;
}

torch::Tensor functional(const MlpJet& j, uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  auto opt = j.value.options().requires_grad(false);
  const torch::Tensor& h = second(j);
  auto c1 = torch::randn(j.value.sizes(), gen, opt);
  auto c2 = torch::randn(j.grad.sizes(), gen, opt);
  auto c3 = torch::randn(h.sizes(), gen, opt);
  auto l = (c1 * j.value).sum() + (c2 * j.grad).sum() + (c3 * h).sum() +
           (j.value.pow(2) * j.grad.select(1, 0).unsqueeze(1)).sum();
  if (h.size(1) > 0) l = l + (h.pow(2)).sum();
  return l;
}

struct Comparison {
  double value = 0, grad = 0, hess = 0, params = 0;
};

// weighted / generator: per-point weights in [0.2, 2.2) (the generator's α
// at each point), so that the fused jet runs its one-stream weighted mode;
// the generator mode adds per-point first-order coefficients in [-1.5, 1.5)
// along every input.
Comparison compare(const NetCase& c, torch::Dtype dtype, JetIsa isa, int64_t n_points, uint64_t seed,
                   JetMode mode = JetMode::diagonal) {
  PinnMlp net = make_net(c, dtype, seed);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 1000);
  auto z = torch::rand({n_points, c.k + 1}, gen, torch::TensorOptions().dtype(dtype)) * 3.0 - 1.5;
  torch::Tensor w, b;
  const bool weighted = mode != JetMode::diagonal;
  if (weighted) w = torch::rand({n_points, c.k}, gen, torch::TensorOptions().dtype(dtype)) * 2.0 + 0.2;
  if (mode == JetMode::generator)
    b = torch::rand({n_points, c.k + 1}, gen, torch::TensorOptions().dtype(dtype)) * 3.0 - 1.5;

  auto params = net->parameters();
  MlpJet ref = mlp_jet_autograd(net, z, c.k, w, b);
  auto gref = torch::autograd::grad({functional(ref, seed + 7)}, params);
  MlpJet jet = mlp_jet_fused(net, z, c.k, isa, w, b);
  auto gjet = torch::autograd::grad({functional(jet, seed + 7)}, params);

  Comparison r;
  r.value = rel_err(jet.value, ref.value);
  r.grad = rel_err(jet.grad, ref.grad);
  r.hess = c.k > 0 ? rel_err(second(jet), second(ref)) : 0.0;
  for (size_t i = 0; i < params.size(); ++i) r.params = std::max(r.params, rel_err(gjet[i], gref[i]));
  EXPECT_EQ(jet.value.sizes(), ref.value.sizes());
  EXPECT_EQ(jet.grad.sizes(), ref.grad.sizes());
  EXPECT_EQ(second(jet).sizes(), second(ref).sizes());
  EXPECT_EQ(jet.hess_diag.defined(), !weighted);
  EXPECT_EQ(jet.generator.defined(), mode == JetMode::generator);
  if (weighted) {
    EXPECT_EQ(second(jet).size(1), 1);
    // The reference's weighted sum (or generator) is formed from the
    // diagonal and the full gradient.
    MlpJet diag = mlp_jet_autograd(net, z, c.k);
    auto lap = (w * diag.hess_diag).sum(1, true);
    if (mode == JetMode::weighted) EXPECT_LT(rel_err(ref.hess_weighted, lap), 1e-14);
    if (mode == JetMode::generator) {
      EXPECT_LT(rel_err(ref.generator, (b * diag.grad).sum(1, true) + lap), 1e-14);
      EXPECT_EQ(jet.grad.sizes(), (std::vector<int64_t>{n_points, c.k}));  // along the features only
      EXPECT_LT(rel_err(ref.grad, diag.grad.narrow(1, 0, c.k)), 1e-15);
    }
  }
  return r;
}

std::vector<JetIsa> isas() {
  std::vector<JetIsa> v;
  for (JetIsa i : {JetIsa::generic, JetIsa::avx2, JetIsa::avx512})
    if (jet_isa_available(i)) v.push_back(i);
  return v;
}

// Every network shape, activation, k and instruction set in float64:
// values, derivatives and the parameter gradients of a functional of them
// within `tol` of autograd's.
void expect_all_cases_match(JetMode mode, uint64_t seed, double tol) {
  for (JetIsa isa : isas()) {
    for (const auto& c : net_cases()) {
      // 150 points: two full blocks and a padded one.
      Comparison r = compare(c, torch::kDouble, isa, 150, seed++, mode);
      SCOPED_TRACE(describe(c) + " isa=" + to_string(isa));
      EXPECT_LT(r.value, tol);
      EXPECT_LT(r.grad, tol);
      EXPECT_LT(r.hess, tol);
      EXPECT_LT(r.params, tol);
    }
  }
}

TEST(FusedJet, Float64MatchesAutogradToOneEMinus10) { expect_all_cases_match(JetMode::diagonal, 11, 1e-10); }

// The weighted mode: one second-order stream carrying sum_j w_j u_jj with
// per-point weights, against autograd's weighted diagonal.
TEST(FusedJet, WeightedModeFloat64MatchesAutogradToOneEMinus10) {
  expect_all_cases_match(JetMode::weighted, 3000, 1e-10);
}

// The generator mode: the weighted stream also carries sum_k b_k du/dz_k,
// with no first-order stream along the last input.
TEST(FusedJet, GeneratorModeFloat64MatchesAutogradToOneEMinus10) {
  expect_all_cases_match(JetMode::generator, 6000, 1e-10);
}

TEST(FusedJet, Float32AgreesWithAutograd) {
  uint64_t seed = 500;
  for (JetIsa isa : isas()) {
    for (const auto& c : net_cases()) {
      Comparison r = compare(c, torch::kFloat, isa, 150, seed++);
      SCOPED_TRACE(describe(c) + " isa=" + to_string(isa));
      // float32 eps is 1.2e-7; a few hundred roundings per output.
      EXPECT_LT(r.value, 2e-5);
      EXPECT_LT(r.grad, 2e-5);
      EXPECT_LT(r.hess, 2e-5);
      EXPECT_LT(r.params, 2e-5);
    }
  }
}

TEST(FusedJet, OutputsHaveTheAutogradShapesAndDtype) {
  NetCase c{{8, 8}, "tanh", 2};
  PinnMlp net = make_net(c, torch::kFloat, 3);
  auto z = torch::rand({5, 3});
  MlpJet j = mlp_jet_fused(net, z, 0);
  EXPECT_EQ(j.value.sizes(), (std::vector<int64_t>{5, 1}));
  EXPECT_EQ(j.grad.sizes(), (std::vector<int64_t>{5, 3}));
  EXPECT_EQ(j.hess_diag.sizes(), (std::vector<int64_t>{5, 0}));
  EXPECT_EQ(j.value.scalar_type(), torch::kFloat);
  EXPECT_TRUE(j.value.requires_grad());
}

TEST(FusedJet, LinearNetworkIsExact) {
  NetCase c{{}, "tanh", 2};
  PinnMlp net = make_net(c, torch::kDouble, 4);
  auto z = torch::rand({70, 3}, torch::kDouble);
  MlpJet j = mlp_jet_fused(net, z, 2);
  const auto& lin = net->layers().back();
  EXPECT_LT(rel_err(j.value, torch::matmul(z, lin->weight.t()) + lin->bias), 1e-14);
  EXPECT_LT(rel_err(j.grad, lin->weight.expand({70, 3})), 1e-15);
  EXPECT_EQ(j.hess_diag.abs().max().item<double>(), 0.0);
  // d/dW of sum(value) is the column sums of z; d/db is N.
  auto g = torch::autograd::grad({j.value.sum() + j.grad.sum()}, {lin->weight, lin->bias});
  EXPECT_LT(rel_err(g[0], z.sum(0, true) + 70.0), 1e-14);
  EXPECT_NEAR(g[1].item<double>(), 70.0, 1e-12);
}

TEST(FusedJet, RejectsPointsThatRequireGrad) {
  NetCase c{{8}, "tanh", 1};
  PinnMlp net = make_net(c, torch::kFloat, 3);
  auto z = torch::rand({4, 2}).requires_grad_(true);
  EXPECT_THROW(mlp_jet_fused(net, z, 1), c10::Error);
}

// A residual-style loss of the value PDE, r u - u_t - sum drift_i u_i -
// 1/2 sum alpha_i u_ii, plus a data term, trained with Adam by either path.
// weighted: the jet takes alpha as per-point weights; generator: the whole
// operator u_t + sum drift_i u_i + 1/2 sum alpha_i u_ii as one stream (the
// trainer's way).
std::vector<double> train_curve(Derivatives derivatives, int steps, JetMode mode = JetMode::diagonal) {
  NetCase c{{16, 16}, "tanh", 2};
  PinnMlp net = make_net(c, torch::kDouble, 42);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(9);
  auto opt = torch::TensorOptions().dtype(torch::kDouble);
  auto z = torch::rand({130, 3}, gen, opt);
  auto zd = torch::rand({20, 3}, gen, opt);
  auto target = (zd.narrow(1, 0, 2).pow(2)).sum(1, true);
  auto xi = z.narrow(1, 0, 2);
  auto r = 0.5 * xi.pow(2).sum(1, true);
  auto drift = -xi;
  auto alpha = torch::tensor({0.8, 1.2}, opt);
  auto alpha_n = (alpha + 0.3 * xi).contiguous();  // per point
  DerivativePath path = resolve_derivatives(net->options(), 2, derivatives, nullptr);
  torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(1e-2));
  std::vector<double> curve;
  const auto first = torch::cat({drift, torch::ones({130, 1}, opt)}, 1);
  for (int s = 0; s < steps; ++s) {
    adam.zero_grad();
    torch::Tensor res;
    if (mode == JetMode::generator) {
      MlpJet j = mlp_jet(net, z, 2, path, 0.5 * alpha_n, first);
      res = r * j.value - j.generator;
    } else {
      const bool weighted = mode == JetMode::weighted;
      MlpJet j = mlp_jet(net, z, 2, path, weighted ? alpha_n : torch::Tensor());
      res = r * j.value - j.grad.select(1, 2).unsqueeze(1) - (drift * j.grad.narrow(1, 0, 2)).sum(1, true) -
            0.5 * (weighted ? j.hess_weighted : (alpha_n * j.hess_diag).sum(1, true));
    }
    auto loss = res.pow(2).mean() + (net->forward(zd) - target).pow(2).mean();
    loss.backward();
    adam.step();
    curve.push_back(loss.item<double>());
  }
  return curve;
}

TEST(FusedJet, HundredAdamStepsFollowTheAutogradLossCurve) {
  auto ag = train_curve(Derivatives::autograd, 100);
  auto jet = train_curve(Derivatives::jet, 100);
  ASSERT_EQ(ag.size(), jet.size());
  // The run must actually move, or agreement would be trivial.
  EXPECT_LT(ag.back(), 0.5 * ag.front());
  for (size_t i = 0; i < ag.size(); ++i) EXPECT_NEAR(jet[i], ag[i], 1e-8 * std::abs(ag[i])) << "step " << i;
}

TEST(FusedJet, WeightedModeFollowsTheDiagonalAutogradLossCurve) {
  auto ag = train_curve(Derivatives::autograd, 100);  // the diagonal, weighted afterwards
  auto jet = train_curve(Derivatives::jet, 100, JetMode::weighted);
  ASSERT_EQ(ag.size(), jet.size());
  EXPECT_LT(ag.back(), 0.5 * ag.front());
  for (size_t i = 0; i < ag.size(); ++i) EXPECT_NEAR(jet[i], ag[i], 1e-8 * std::abs(ag[i])) << "step " << i;
}

TEST(FusedJet, GeneratorModeFollowsTheDiagonalAutogradLossCurve) {
  auto ag = train_curve(Derivatives::autograd, 100);  // the diagonal and the full gradient, combined afterwards
  auto jet = train_curve(Derivatives::jet, 100, JetMode::generator);
  auto ag_gen = train_curve(Derivatives::autograd, 100, JetMode::generator);
  ASSERT_EQ(ag.size(), jet.size());
  EXPECT_LT(ag.back(), 0.5 * ag.front());
  for (size_t i = 0; i < ag.size(); ++i) {
    EXPECT_NEAR(jet[i], ag[i], 1e-8 * std::abs(ag[i])) << "step " << i;
    EXPECT_NEAR(ag_gen[i], ag[i], 1e-8 * std::abs(ag[i])) << "step " << i;
  }
}

TEST(FusedJet, GeneratorCoefficientsMustBePointsByInputsAndComeWithWeights) {
  NetCase c{{8}, "tanh", 2};
  PinnMlp net = make_net(c, torch::kDouble, 3);
  auto z = torch::rand({6, 3}, torch::kDouble);
  auto w = torch::ones({6, 2}, torch::kDouble);
  EXPECT_THROW(mlp_jet_fused(net, z, 2, JetIsa::automatic, torch::Tensor(), torch::ones({6, 3}, torch::kDouble)),
               c10::Error);
  EXPECT_THROW(mlp_jet_fused(net, z, 2, JetIsa::automatic, w, torch::ones({6, 2}, torch::kDouble)), c10::Error);
  EXPECT_THROW(mlp_jet_autograd(net, z, 2, w, torch::ones({5, 3}, torch::kDouble)), c10::Error);
  // q = 0: a first-order generator, two streams; grad has no columns.
  auto b = torch::rand({6, 3}, torch::kDouble);
  MlpJet j = mlp_jet_fused(net, z, 0, JetIsa::automatic, torch::ones({6, 0}, torch::kDouble), b);
  EXPECT_EQ(j.grad.sizes(), (std::vector<int64_t>{6, 0}));
  MlpJet full = mlp_jet_autograd(net, z, 0);
  EXPECT_LT(rel_err(j.generator, (b * full.grad).sum(1, true)), 1e-13);
}

TEST(FusedJet, WeightsMustBePointsByQ) {
  NetCase c{{8}, "tanh", 2};
  PinnMlp net = make_net(c, torch::kDouble, 3);
  auto z = torch::rand({6, 3}, torch::kDouble);
  EXPECT_THROW(mlp_jet_fused(net, z, 2, JetIsa::automatic, torch::ones({6, 1}, torch::kDouble)), c10::Error);
  EXPECT_THROW(mlp_jet_fused(net, z, 2, JetIsa::automatic, torch::ones({5, 2}, torch::kDouble)), c10::Error);
  EXPECT_THROW(mlp_jet_autograd(net, z, 2, torch::ones({6, 3}, torch::kDouble)), c10::Error);
  // q = 0 with weights: no second-order stream at all.
  MlpJet j = mlp_jet_fused(net, z, 0, JetIsa::automatic, torch::ones({6, 0}, torch::kDouble));
  EXPECT_EQ(j.hess_weighted.sizes(), (std::vector<int64_t>{6, 0}));
}

TEST(DerivativeSelection, SupportedModelsResolveToTheRequestedPath) {
  PinnOptions o;  // the default 3 x 32 tanh
  std::ostringstream log;
  EXPECT_TRUE(jet_supports(o, 2));
  EXPECT_EQ(resolve_derivatives(o, 2, Derivatives::jet, &log), DerivativePath::jet);
  EXPECT_EQ(resolve_derivatives(o, 2, Derivatives::automatic, &log), DerivativePath::jet);
  EXPECT_EQ(resolve_derivatives(o, 2, Derivatives::autograd, &log), DerivativePath::autograd);
  EXPECT_TRUE(log.str().empty());
  for (const std::string a : {"sin", "softplus"}) {
    o.activation = *parse_enum<Activation>(a);
    EXPECT_TRUE(jet_supports(o, 2)) << a;
  }
}

TEST(DerivativeSelection, UnsupportedModelFallsBackWithANoticeUnderAuto) {
  PinnOptions o;
  o.activation = Activation::gelu;
  std::string why;
  EXPECT_FALSE(jet_supports(o, 2, &why));
  EXPECT_NE(why.find("gelu"), std::string::npos) << why;
  std::ostringstream log;
  EXPECT_EQ(resolve_derivatives(o, 2, Derivatives::automatic, &log), DerivativePath::autograd);
  EXPECT_NE(log.str().find("train.derivatives"), std::string::npos) << log.str();
  EXPECT_NE(log.str().find("autograd"), std::string::npos) << log.str();

  // The fallback evaluates exactly the autograd jet.
  torch::manual_seed(5);
  PinnMlp net(o);
  auto z = torch::rand({10, 3});
  std::ostringstream log2;
  MlpJet a = mlp_jet(net, z, 2, Derivatives::automatic, &log2);
  MlpJet b = mlp_jet_autograd(net, z, 2);
  EXPECT_TRUE(torch::equal(a.value, b.value));
  EXPECT_TRUE(torch::equal(a.hess_diag, b.hess_diag));
  EXPECT_FALSE(log2.str().empty());
}

TEST(DerivativeSelection, UnsupportedModelIsAnInputErrorWhenJetIsExplicit) {
  PinnOptions o;
  o.activation = Activation::gelu;
  try {
    resolve_derivatives(o, 2, Derivatives::jet, nullptr);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    std::string m = e.what();
    EXPECT_EQ(m.rfind("train.derivatives:", 0), 0u) << m;
    EXPECT_NE(m.find("gelu"), std::string::npos) << m;
  }
  PinnOptions ok;
  EXPECT_FALSE(jet_supports(ok, 4));  // q > d
  EXPECT_THROW(resolve_derivatives(ok, 4, Derivatives::jet, nullptr), InputError);
}

TEST(JetFlops, CountsTheStreamGemms) {
  PinnOptions o;  // 3 -> 32 -> 32 -> 32 -> 1, q = 2: six streams
  // forward + dW: 2 * 2 * 6 * (96 + 1024 + 1024 + 32); dH: 2 * 6 * (1024 + 1024 + 32).
  double per_point = 4.0 * 6 * 2176 + 2.0 * 6 * 2080;
  EXPECT_DOUBLE_EQ(jet_flops(o, 2, 10), 10 * per_point);
  // Weighted: five streams; generator: four (no first-order stream along t).
  EXPECT_DOUBLE_EQ(jet_flops(o, 2, 10, JetMode::weighted), 10 * per_point * 5 / 6);
  EXPECT_DOUBLE_EQ(jet_flops(o, 2, 10, JetMode::generator), 10 * per_point * 4 / 6);
}

}  // namespace
}  // namespace pirl::models

namespace pirl::models {
namespace {

// PIRL_JET_ISA pins the kernel variant that `automatic` resolves to (so a
// run made on an AVX2 CPU is reproducible on an AVX-512 one); an unknown
// name, or one this CPU lacks, is an input error naming the variable.
TEST(JetIsaEnvironment, PinsTheVariantAutomaticResolvesTo) {
  struct Restore {
    ~Restore() { unsetenv("PIRL_JET_ISA"); }
  } restore;
  unsetenv("PIRL_JET_ISA");
  const JetIsa widest = jet_isa_selected();
  for (JetIsa isa : isas()) EXPECT_LE(int(isa), int(widest));
  const NetCase c{{16, 9}, "tanh", 2};
  PinnMlp net = make_net(c, torch::kFloat64, 11);
  torch::manual_seed(12);
  const torch::Tensor z = torch::rand({37, c.k + 1}, torch::kFloat64);
  for (JetIsa isa : isas()) {
    SCOPED_TRACE(to_string(isa));
    setenv("PIRL_JET_ISA", to_string(isa).c_str(), 1);
    EXPECT_EQ(jet_isa_selected(), isa);
    const MlpJet pinned = mlp_jet_fused(net, z, c.k);  // automatic
    const MlpJet explicit_isa = mlp_jet_fused(net, z, c.k, isa);
    EXPECT_TRUE(torch::equal(pinned.grad, explicit_isa.grad));
    EXPECT_TRUE(torch::equal(pinned.hess_diag, explicit_isa.hess_diag));
  }
  setenv("PIRL_JET_ISA", "sse9", 1);
  try {
    jet_isa_selected();
    ADD_FAILURE() << "no error for PIRL_JET_ISA=sse9";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("PIRL_JET_ISA=sse9: expected one of generic, avx2, avx512"),
              std::string::npos)
        << e.what();
  }
  if (!jet_isa_available(JetIsa::avx512)) {
    setenv("PIRL_JET_ISA", "avx512", 1);
    EXPECT_THROW(jet_isa_selected(), InputError);
  }
}

}  // namespace
}  // namespace pirl::models
