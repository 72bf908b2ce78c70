// The chunked L-BFGS's stall guard (core/lbfgs.hpp): the verdicts it gives a
// sequence of chunk-start losses, and torch's L-BFGS really sticking once a
// float32 loss reaches its rounding floor, which is what the guard detects.
#include <gtest/gtest.h>

#include "core/lbfgs.hpp"

namespace pirl {
namespace {

using V = LbfgsStall::Verdict;

TEST(LbfgsStall, RestartsOnceThenCallsAStalledFreshStartConverged) {
  LbfgsStall s;
  EXPECT_EQ(s.next(10.0), V::progress);
  EXPECT_EQ(s.next(5.0), V::progress);
  EXPECT_EQ(s.next(5.0), V::restart);  // the chunk that started at 5 ended at 5
  EXPECT_EQ(s.next(4.0), V::progress);  // the fresh optimiser moved on
  EXPECT_EQ(s.next(4.0), V::restart);   // a later stall restarts again
  EXPECT_EQ(s.next(4.0), V::converged);  // and a stalled fresh start is the end
  EXPECT_EQ(s.restarts(), 2);
  LbfgsStall up;
  EXPECT_EQ(up.next(1.0), V::progress);
  EXPECT_EQ(up.next(1.5), V::restart);  // a chunk that ends higher made no progress either
}

// A float32 least-squares fit run in chunks of 20 iterations (run_lbfgs):
// the loss stops moving at its floor and stays there, the guard restarts once
// and then reports convergence, long before the iteration budget.
TEST(LbfgsStall, Float32FitStallsAtItsFloorAndIsDetected) {
  torch::manual_seed(3);
  const auto A = torch::randn({200, 12});
  const auto b = torch::randn({200, 1});
  auto x = torch::zeros({12, 1}).requires_grad_(true);
  int chunks = 0;
  const LbfgsRun run = run_lbfgs(
      {x}, 200 * 20, 20,
      [&]() -> torch::Tensor {
        auto l = (torch::mm(A, x) - b).pow(2).mean();
        l.backward();
        return l;
      },
      [&](int64_t, double) { ++chunks; });
  EXPECT_LT(run.iterations, 200 * 20);  // ended as converged, not by the budget
  EXPECT_EQ(run.iterations, 20 * chunks);
  EXPECT_LT(chunks, 20);
  EXPECT_GE(run.restarts, 1);
  // At the least-squares solution (normal equations in float64).
  const auto Ad = A.to(torch::kDouble), bd = b.to(torch::kDouble);
  const auto xs = torch::linalg_solve(torch::mm(Ad.t(), Ad), torch::mm(Ad.t(), bd));
  EXPECT_LT((x.detach().to(torch::kDouble) - xs).abs().max().item<double>(), 1e-4);
}

// An `after` that moves the parameters and returns true gets a fresh
// optimiser: the chunks after the move retrace a new run_lbfgs started at
// the moved point, bit for bit (torch's L-BFGS, kept, would pair its last
// step with the gradient at the moved point).
TEST(LbfgsRun, AParameterMoveBetweenChunksStartsAFreshOptimiser) {
  torch::manual_seed(5);
  const auto A = torch::randn({60, 8}, torch::kDouble);
  const auto b = torch::randn({60, 1}, torch::kDouble);
  const auto q = torch::randn({8, 1}, torch::kDouble);
  auto loss_of = [&](torch::Tensor& x) {
    return [&]() -> torch::Tensor {
      auto l = (torch::mm(A, x) - b).pow(2).mean() + 0.1 * x.pow(4).sum();  // not quadratic: curvature varies
      l.backward();
      return l;
    };
  };
  auto x = torch::zeros({8, 1}, torch::kDouble).requires_grad_(true);
  std::vector<double> moved_losses;
  const LbfgsRun run = run_lbfgs({x}, 60, 3, loss_of(x), [&](int64_t done, double start) -> bool {
    if (done > 3) moved_losses.push_back(start);
    if (done != 3) return false;
    torch::NoGradGuard ng;
    x.copy_(q);
    return true;
  });
  auto y = q.clone().requires_grad_(true);
  std::vector<double> fresh_losses;
  const LbfgsRun fresh = run_lbfgs({y}, 57, 3, loss_of(y), [&](int64_t, double start) { fresh_losses.push_back(start); });
  EXPECT_EQ(run.iterations, 3 + fresh.iterations);
  EXPECT_EQ(run.restarts, fresh.restarts);
  ASSERT_EQ(moved_losses.size(), fresh_losses.size());
  for (size_t i = 0; i < moved_losses.size(); ++i) EXPECT_EQ(moved_losses[i], fresh_losses[i]) << "chunk " << i;
  EXPECT_TRUE(torch::equal(x.detach(), y.detach()));
}

}  // namespace
}  // namespace pirl
