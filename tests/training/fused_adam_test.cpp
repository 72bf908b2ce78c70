// FusedAdam against torch::optim::Adam: the same trajectory (float64 to
// rounding, float32 to a few ulp per step), the same state format both ways,
// and Adam's own step wherever the fused loop does not apply.
#include <cmath>
#include <sstream>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "training/fused_adam.hpp"

namespace pirl {
namespace {

// A small regression net and its loss: enough parameters of several shapes
// (weights, biases) that a wrong index or a skipped tensor shows.
struct Problem {
  torch::nn::Sequential net;
  torch::Tensor x, y;
  Problem(torch::Dtype dtype, uint64_t seed) {
    torch::manual_seed(seed);
    net = torch::nn::Sequential(torch::nn::Linear(3, 16), torch::nn::Tanh(), torch::nn::Linear(16, 8),
                                torch::nn::Tanh(), torch::nn::Linear(8, 1));
    net->to(dtype);
    auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 7);
    x = torch::rand({64, 3}, gen, torch::TensorOptions().dtype(dtype)) * 2 - 1;
    y = torch::sin(3 * x).sum(1, true);
  }
  torch::Tensor loss() { return (net->forward(x) - y).pow(2).mean(); }
};

template <typename Opt>
double one_step(Problem& p, Opt& opt, double lr) {
  for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
  opt.zero_grad();
  auto l = p.loss();
  l.backward();
  opt.step();
  return l.item<double>();
}

double max_rel_diff(Problem& a, Problem& b) {
  double worst = 0;
  auto pa = a.net->parameters(), pb = b.net->parameters();
  for (size_t i = 0; i < pa.size(); ++i) {
    double scale = pa[i].abs().max().item<double>() + 1e-300;
    worst = std::max(worst, (pa[i] - pb[i]).abs().max().item<double>() / scale);
  }
  return worst;
}

// Runs `steps` steps of both optimisers (a decaying learning rate, as the
// trainer sets it) and returns the largest relative parameter difference.
double trajectory_gap(torch::Dtype dtype, torch::optim::AdamOptions opts, int steps, bool* all_fused = nullptr) {
  Problem a(dtype, 3), b(dtype, 3);
  torch::optim::Adam ref(a.net->parameters(), opts);
  training::FusedAdam fused(b.net->parameters(), opts);
  bool every = true;
  for (int s = 0; s < steps; ++s) {
    double lr = opts.lr() * std::pow(0.1, double(s) / steps);
    double la = one_step(a, ref, lr), lb = one_step(b, fused, lr);
    EXPECT_NEAR(la, lb, 1e-6 * std::abs(la) + 1e-12) << "step " << s;
    if (s > 0) every = every && fused.last_step_fused();
  }
  if (all_fused) *all_fused = every;
  return max_rel_diff(a, b);
}

TEST(FusedAdam, Float64FollowsAdamToRounding) {
  bool fused = false;
  double gap = trajectory_gap(torch::kDouble, torch::optim::AdamOptions(1e-2), 300, &fused);
  EXPECT_TRUE(fused) << "every step after the first should take the fused loop";
  EXPECT_LT(gap, 1e-11);
}

TEST(FusedAdam, Float32FollowsAdam) {
  bool fused = false;
  double gap = trajectory_gap(torch::kFloat, torch::optim::AdamOptions(1e-2), 100, &fused);
  EXPECT_TRUE(fused);
  EXPECT_LT(gap, 1e-4);
}

TEST(FusedAdam, WeightDecayAndBetasAsAdam) {
  auto opts = torch::optim::AdamOptions(5e-3).weight_decay(0.1).betas({0.8, 0.99}).eps(1e-6);
  bool fused = false;
  EXPECT_LT(trajectory_gap(torch::kDouble, opts, 200, &fused), 1e-11);
  EXPECT_TRUE(fused);
}

TEST(FusedAdam, AmsgradTakesAdamsOwnStep) {
  auto opts = torch::optim::AdamOptions(1e-2).amsgrad(true);
  bool fused = true;
  // Adam's own code: identical, not merely close.
  EXPECT_EQ(trajectory_gap(torch::kDouble, opts, 50, &fused), 0.0);
  EXPECT_FALSE(fused);
}

TEST(FusedAdam, StateIsAdamsBothWays) {
  // 20 steps with FusedAdam, saved; loaded into a plain Adam (and the reverse),
  // then 20 more steps each: the same parameters as 40 uninterrupted steps.
  for (bool fused_first : {true, false}) {
    Problem ref(torch::kDouble, 5), cont(torch::kDouble, 5);
    torch::optim::Adam straight(ref.net->parameters(), torch::optim::AdamOptions(1e-2));
    for (int s = 0; s < 40; ++s) one_step(ref, straight, 1e-2);

    std::unique_ptr<torch::optim::Adam> first, second;
    if (fused_first)
      first = std::make_unique<training::FusedAdam>(cont.net->parameters(), torch::optim::AdamOptions(1e-2));
    else
      first = std::make_unique<torch::optim::Adam>(cont.net->parameters(), torch::optim::AdamOptions(1e-2));
    for (int s = 0; s < 20; ++s) one_step(cont, *first, 1e-2);
    std::stringstream buf;
    {
      torch::serialize::OutputArchive ar;
      first->save(ar);
      ar.save_to(buf);
    }
    if (fused_first)
      second = std::make_unique<torch::optim::Adam>(cont.net->parameters(), torch::optim::AdamOptions(1e-2));
    else
      second = std::make_unique<training::FusedAdam>(cont.net->parameters(), torch::optim::AdamOptions(1e-2));
    {
      torch::serialize::InputArchive ar;
      ar.load_from(buf);
      second->load(ar);
    }
    for (int s = 0; s < 20; ++s) one_step(cont, *second, 1e-2);
    if (!fused_first) {
      auto* f = dynamic_cast<training::FusedAdam*>(second.get());
      ASSERT_NE(f, nullptr);
      EXPECT_TRUE(f->last_step_fused()) << "a loaded state should be used by the fused loop at once";
    }
    EXPECT_LT(max_rel_diff(ref, cont), 1e-11) << (fused_first ? "fused then Adam" : "Adam then fused");
  }
}

TEST(FusedAdam, ParametersWithoutGradientsAreLeftAlone) {
  Problem p(torch::kDouble, 9);
  auto params = p.net->parameters();
  training::FusedAdam opt(params, torch::optim::AdamOptions(1e-2));
  auto frozen = params.back().clone();
  for (int s = 0; s < 5; ++s) {
    opt.zero_grad();
    p.loss().backward();
    params.back().mutable_grad() = torch::Tensor();  // the output bias gets no gradient
    opt.step();
  }
  EXPECT_TRUE(opt.last_step_fused());
  EXPECT_TRUE(torch::equal(params.back(), frozen));
  EXPECT_FALSE(torch::equal(params.front(), Problem(torch::kDouble, 9).net->parameters().front()));
}

}  // namespace
}  // namespace pirl
