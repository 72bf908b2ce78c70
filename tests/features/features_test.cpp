// Feature learning: the shared comparison-theorem coefficients against closed
// forms, the two L_CT variants on features that satisfy / violate Assumption
// 1, the representation metric's affine invariance, the TorchScript round
// trip of the encoder (C++, the feature-map adapter, Python), and the CLI.
#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <chrono>

#include <gtest/gtest.h>
#include <torch/script.h>
#include <torch/torch.h>

#include "core/device.hpp"
#include "core/error.hpp"
#include "features/learn.hpp"
#include "io/config.hpp"
#include "models/autoencoder.hpp"
#include "reduction/coefficients.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

systems::Sde sde_3d() {
  auto cfg = io::load_config(test::source_path("experiments/features_3d.json"));
  return systems::Sde::from_options(cfg.system, false);
}

at::Tensor box(int64_t B, int64_t n, uint64_t seed) {
  torch::manual_seed(seed);
  return torch::rand({B, n}, torch::kFloat64);
}

at::Tensor sigma_of(const systems::Sde& sde) {
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> s = sde.sigma().matrix();
  return torch::from_blob(s.data(), {s.rows(), s.cols()}, torch::kFloat64).clone();
}

// a_i = |σᵀw_i|², a_i b_i = w_iᵀ A x for p = W x; and a nonlinear feature
// p = x1² with σ = I: a = 4x1², a b = 2x1 (x1 + x3) + 1.
TEST(FeatureCoefficients, MatchClosedForms) {
  const auto sde = sde_3d();
  const at::Tensor sigma = sigma_of(sde);
  at::Tensor X = box(64, 3, 1).requires_grad_(true);
  at::Tensor W = torch::tensor({1.0, 1.0, 0.0, 0.0, 0.0, 1.0}, torch::kFloat64).view({2, 3});
  at::Tensor A = torch::tensor({1.0, 0.0, 1.0, 0.0, 1.0, -1.0, 0.0, 0.0, 1.0}, torch::kFloat64).view({3, 3});
  auto co = reduction::feature_coefficients(sde, sigma, X, torch::mm(X, W.t()), false);
  EXPECT_LT((co.a - torch::tensor({2.0, 1.0}, torch::kFloat64)).abs().max().item<double>(), 1e-12);
  at::Tensor drift = torch::mm(torch::mm(X.detach(), A.t()), W.t());  // (A x)·w_i
  EXPECT_LT((co.drift - drift).abs().max().item<double>(), 1e-12);
  // Linear features keep their values on the level sets: x1 + x2 has drift x1 + x2 (eigenvalue 1).
  EXPECT_LT((co.drift.select(1, 0) - (X.select(1, 0) + X.select(1, 1)).detach()).abs().max().item<double>(), 1e-12);

  at::Tensor x1 = X.select(1, 0);
  auto nl = reduction::feature_coefficients(sde, sigma, X, (x1 * x1).unsqueeze(1), false);
  at::Tensor xd = X.detach();
  EXPECT_LT((nl.a.select(1, 0) - 4 * xd.select(1, 0).pow(2)).abs().max().item<double>(), 1e-12);
  EXPECT_LT((nl.drift.select(1, 0) - (2 * xd.select(1, 0) * (xd.select(1, 0) + xd.select(1, 2)) + 1)).abs().max().item<double>(),
            1e-12);
  // The advection part ∇p·f: the whole drift of a linear feature, the drift less ½Δp = 1 for x1².
  EXPECT_LT((co.advection - drift).abs().max().item<double>(), 1e-12);
  EXPECT_LT((nl.advection.select(1, 0) - 2 * xd.select(1, 0) * (xd.select(1, 0) + xd.select(1, 2))).abs().max().item<double>(),
            1e-12);
}

TEST(FeatureLosses, ZeroForTrueFeaturesPositiveForViolations) {
  const auto sde = sde_3d();
  const at::Tensor sigma = sigma_of(sde);
  at::Tensor X = box(1000, 3, 2).requires_grad_(true);
  auto x = [&](int j) { return X.select(1, j); };
  const at::Tensor truth = torch::stack({x(0) + x(1), x(2)}, 1);
  // Scaled and shifted true features are just as good (the loss is scale-invariant).
  const at::Tensor scaled = torch::stack({3.0 * (x(0) + x(1)) + 1.0, 0.5 * x(2)}, 1);
  // Violates Assumption 1: a = |∇p|² = 8(x1+x2)² + 4x3² varies on the level sets of p = (x1+x2)² + x3².
  const at::Tensor radial = torch::stack({(x(0) + x(1)).pow(2) + x(2).pow(2), x(2)}, 1);
  // Satisfies Assumption 1 per feature (eigen-directions of Aᵀ), but the two are correlated.
  const at::Tensor mixed = torch::stack({x(0) + x(1) + x(2), x(2)}, 1);
  for (const auto* P : {&truth, &scaled}) {
    EXPECT_LT(features::ct_loss_preimage(sde, sigma, X, *P, features::preimage_bins(*P, 0.2), 1.0).item<double>(), 1e-20);
    EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, *P, 0.5, 1.0).item<double>(), 1e-20);
  }
  // A coarse threshold (few, wide groups) does not change that: the trend in p_i is removed per group.
  EXPECT_LT(features::ct_loss_preimage(sde, sigma, X, truth, features::preimage_bins(truth, 5.0)).item<double>(), 1e-20);
  const double pre = features::ct_loss_preimage(sde, sigma, X, radial, features::preimage_bins(radial, 0.2)).item<double>();
  const double tan = features::ct_loss_tangential(sde, sigma, X, radial, 0.5).item<double>();
  EXPECT_GT(pre, 1e-3);
  EXPECT_GT(tan, 1e-2);
  // The cross-diffusion penalty alone flags the correlated pair.
  EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, mixed, 0.5, 0.0).item<double>(), 1e-20);
  EXPECT_GT(features::ct_loss_tangential(sde, sigma, X, mixed, 0.5, 1.0).item<double>(), 0.1);
  // A monotone warp of a true feature satisfies Assumption 1 (a = 9ξ⁴|w|²
  // is a function of ξ), so L_CT is zero; the unit-diffusion term flags its
  // parametrisation, and is zero for the true (and scaled) features.
  const at::Tensor warped = torch::stack({(x(0) + x(1)).pow(3), x(2)}, 1);
  EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, warped, 0.5, {1.0, 0.0}).item<double>(), 1e-20);
  const double unit_warped = features::ct_loss_tangential(sde, sigma, X, warped, 0.5, {1.0, 1.0}).item<double>();
  // Var(a)/ā² of a ∝ s⁴, s = x1 + x2 triangular on [0, 2]: E s⁸/(E s⁴)² − 1 = 1.66, halved over k = 2.
  EXPECT_GT(unit_warped, 0.5);
  for (const auto* P : {&truth, &scaled}) {
    EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, *P, 0.5, {1.0, 1.0}).item<double>(), 1e-20);
    EXPECT_LT(features::ct_loss_preimage(sde, sigma, X, *P, features::preimage_bins(*P, 0.2), {1.0, 1.0}).item<double>(),
              1e-20);
  }
  // The split term (the advection part's own variation) is zero for the true
  // features too, and adds to the loss of a violating one.
  for (const auto* P : {&truth, &scaled}) {
    EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, *P, 0.5, {1.0, 0.0, 1.0}).item<double>(), 1e-20);
    EXPECT_LT(features::ct_loss_preimage(sde, sigma, X, *P, features::preimage_bins(*P, 0.2), {1.0, 0.0, 1.0}).item<double>(),
              1e-20);
  }
  // x1 - x2 has the advection x1 - x2 + 2x3 (and no curvature): the split term doubles its penalty.
  const at::Tensor diff = torch::stack({x(0) - x(1), x(2)}, 1);
  const double tan0 = features::ct_loss_tangential(sde, sigma, X, diff, 0.5).item<double>();
  EXPECT_GT(tan0, 1e-2);
  EXPECT_NEAR(features::ct_loss_tangential(sde, sigma, X, diff, 0.5, {0.0, 0.0, 1.0}).item<double>(), 2 * tan0,
              1e-9 * tan0);
  const auto bins = features::preimage_bins(diff, 0.2);
  const double pre0 = features::ct_loss_preimage(sde, sigma, X, diff, bins).item<double>();
  EXPECT_GT(pre0, 1e-3);
  EXPECT_NEAR(features::ct_loss_preimage(sde, sigma, X, diff, bins, {0.0, 0.0, 1.0}).item<double>(), 2 * pre0,
              1e-9 * pre0);
  // drift_norm "variation": the violation over the drift's own variation.
  // Tangential, for x1 − x2: |P⊥∇d|²/|∇d|² = |(0, 0, 2)|²/|(1, −1, 2)|² = 2/3,
  // whatever ℓ, over k = 2; preimage: the within-group share of the drift's
  // variance, in (0, 1]. Both stay zero for the true features.
  const features::CtTerms by_variation{0.0, 0.0, 0.0, true};
  EXPECT_NEAR(features::ct_loss_tangential(sde, sigma, X, diff, 0.5, by_variation).item<double>(), 1.0 / 3.0, 1e-12);
  const double pre_var = features::ct_loss_preimage(sde, sigma, X, diff, bins, by_variation).item<double>();
  EXPECT_GT(pre_var, 1e-3);
  EXPECT_LE(pre_var, 0.5);
  for (const auto* P : {&truth, &scaled}) {
    EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, *P, 0.5, by_variation).item<double>(), 1e-20);
    EXPECT_LT(
        features::ct_loss_preimage(sde, sigma, X, *P, features::preimage_bins(*P, 0.2), by_variation).item<double>(),
        1e-20);
  }
  // Differentiable: the loss has a gradient with respect to what made P.
  at::Tensor w = torch::tensor({1.0, 0.0}, torch::kFloat64).requires_grad_(true);
  at::Tensor P = torch::stack({x(0) + x(1) + w[1] * x(2).pow(2), x(2)}, 1);
  at::Tensor g = torch::autograd::grad({features::ct_loss_tangential(sde, sigma, X, P, 0.5)}, {w})[0];
  EXPECT_TRUE(std::isfinite(g[1].item<double>()));
}

// Why the five-layer rows of the 3-d study carry an x1 − x2 leak in their
// x3-like feature, and not in the other one (README, Feature learning). A =
// I + N with N's only nonzero row the third (Nᵀw = (w1 − w2)e3), so tilting
// a true feature by ε is seen by L_CT (w_cross, w_unit, w_split all 1, as
// features_3d) in three ways, with these closed forms (ℓ = 0.5):
//  - x1 + x2 tilted toward x1 − x2: its drift gains 2εx3, orthogonal to its
//    gradient: L_CT = ε²/mean(d1²), quadratic;
//  - x3 tilted toward x1 + x2: Aᵀw = w, but the two features now share
//    noise: the cross-diffusion term is 2ε²/(1 + 2ε²), quadratic;
//  - x3 tilted toward x1 − x2: Aᵀw = w + 2εe3, whose part orthogonal to w is
//    only (−2ε², 2ε², 4ε³)/(1 + 2ε²), and the gradients stay orthogonal:
//    L_CT = 2ε⁴/((1 + 2ε²) mean(d2²)), quartic.
// So at the leak the runs show (ε ≈ 1e-4), L_CT is ~1e-16, far below any
// polish's loss: only L_RC, quadratic in ε, pins that direction.
TEST(FeatureLosses, OnlyTheReconstructionPinsTheX3FeaturesTiltTowardX1MinusX2) {
  const auto sde = sde_3d();
  const at::Tensor sigma = sigma_of(sde);
  at::Tensor X = box(2000, 3, 5).requires_grad_(true);
  auto x = [&](int j) { return X.select(1, j); };
  const at::Tensor xd = X.detach();
  const features::CtTerms terms{1.0, 1.0, 1.0};
  auto loss = [&](const at::Tensor& P) { return features::ct_loss_tangential(sde, sigma, X, P, 0.5, terms).item<double>(); };
  auto mean_sq = [&](double w1, double w2, double w3) {
    return (w1 * xd.select(1, 0) + w2 * xd.select(1, 1) + w3 * xd.select(1, 2)).pow(2).mean().item<double>() + 1e-12;
  };
  for (const double e : {1e-1, 1e-2, 1e-3}) {
    const double first = loss(torch::stack({x(0) + x(1) + e * (x(0) - x(1)), x(2)}, 1));
    EXPECT_NEAR(first, e * e / mean_sq(1 + e, 1 - e, 2 * e), 1e-9 * first) << "ε = " << e;
    const double cross = loss(torch::stack({x(0) + x(1), x(2) + e * (x(0) + x(1))}, 1));
    EXPECT_NEAR(cross, 2 * e * e / (1 + 2 * e * e), 1e-9 * cross) << "ε = " << e;
    const double leak = loss(torch::stack({x(0) + x(1), x(2) + e * (x(0) - x(1))}, 1));
    EXPECT_NEAR(leak, 2 * std::pow(e, 4) / ((1 + 2 * e * e) * mean_sq(e, -e, 1 + 2 * e)), 1e-6 * leak) << "ε = " << e;
    EXPECT_LT(leak, 10 * e * e * first) << "ε = " << e;
  }
}

// Why a symmetric box cannot identify the features of features_20d's system
// (which therefore samples [0, 1]^20): on [-1, 1]^20 the squares of the true features (block sums ξ_i) satisfy
// Assumption 1 exactly (a = 40 ξ² and a b = 2λξ² + 10, λ the block's eigenvalue, are functions of ξ²,
// no cross-diffusion) and reconstruct the even cost c = 0.1 ξ1² + 0.05 ξ2²
// linearly, so L_RC and L_CT are both zero for them; yet no affine map takes
// ξ² to the odd ξ: the representation error is ~100 %. Only the
// unit-diffusion term tells them apart, and on a box where ξ > 0 they are a
// monotone warp that it rules out.
TEST(FeatureLosses, SquaredFeaturesAreExactOnASymmetricBox) {
  auto cfg = io::load_config(test::source_path("experiments/features_20d.json"));
  const auto sde = systems::Sde::from_options(cfg.system, false);
  const at::Tensor sigma = sigma_of(sde);
  at::Tensor X = (box(2000, 20, 7) * 2 - 1).requires_grad_(true);
  const at::Tensor xi = torch::stack({X.narrow(1, 0, 10).sum(1), X.narrow(1, 10, 10).sum(1)}, 1);
  const at::Tensor sq = xi.pow(2);
  EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, sq, 1.0, {1.0, 0.0}).item<double>(), 1e-20);
  EXPECT_LT(features::ct_loss_tangential(sde, sigma, X, xi, 1.0, {1.0, 1.0}).item<double>(), 1e-20);
  EXPECT_GT(features::ct_loss_tangential(sde, sigma, X, sq, 1.0, {1.0, 1.0}).item<double>(), 0.5);
  Eigen::MatrixXd L = tensor_to_matrix(sq.detach()), R = tensor_to_matrix(xi.detach());
  EXPECT_GT(features::representation_error(L, R).pct, 90.0);
  EXPECT_LT(features::representation_error(R, R).pct, 1e-9);
}

// Why features_20d's ring couples odd offsets: with only even offsets (its
// system until 2026-12-15: diagonal 1.1, bands ±0.1 at 2, 4, 6, 8) A maps even
// coordinates to even ones, so the even-index and the odd-index sums of a
// block are separately exact features with the block sum's eigenvalue 1.1:
// a 4-dimensional family of exact linear features, of which the cost pins
// only the span's first direction firmly (the second only through the cost's
// curvature). With bands 0.3, 0.2, 0.1 at offsets 1, 2, 3 and diagonals 1.0
// and -0.2, each block sum is the only exact linear feature with its
// eigenvalue (1.6 and 0.4, so that no mixture of the two is exact either, and
// the cost's linear part needs both); block 1's even-index sum then has
// Aᵀw = 1.2 on even and 0.4 on odd coordinates, and L_CT = 0.4²·5 /
// mean(d²) ≈ 0.048 per term (d = 1.2E + 0.4O), so its L_CT is far from 0.
TEST(FeatureLosses, OnlyTheBlockSumsAreExactOnTheRing) {
  auto even_sum_and_block2 = [](const at::Tensor& X) {
    at::Tensor E = X.narrow(1, 0, 10).index_select(1, torch::arange(0, 10, 2)).sum(1);
    return torch::stack({E, X.narrow(1, 10, 10).sum(1)}, 1);
  };
  auto block_sums = [](const at::Tensor& X) {
    return torch::stack({X.narrow(1, 0, 10).sum(1), X.narrow(1, 10, 10).sum(1)}, 1);
  };
  const std::string path = test::source_path("experiments/features_20d.json");
  const auto ring = systems::Sde::from_options(io::load_config(path).system, false);
  const auto even = systems::Sde::from_options(
      io::load_config(path, {"system.drift.A.banded.diagonal=1.1",
                             "system.drift.A.banded.bands=[{\"offset\":2,\"value\":0.1},{\"offset\":4,\"value\":0.1},"
                             "{\"offset\":6,\"value\":-0.1},{\"offset\":8,\"value\":-0.1}]"})
          .system,
      false);
  at::Tensor X = box(4000, 20, 11).requires_grad_(true);
  const features::CtTerms terms{1.0, 1.0, 1.0};
  for (const auto* sde : {&ring, &even})
    EXPECT_LT(features::ct_loss_tangential(*sde, sigma_of(*sde), X, block_sums(X), 1.0, terms).item<double>(), 1e-20);
  EXPECT_LT(features::ct_loss_tangential(even, sigma_of(even), X, even_sum_and_block2(X), 1.0, terms).item<double>(),
            1e-20);
  // Drift and advection terms of feature 1, each ≈ 0.048, over k = 2.
  EXPECT_NEAR(features::ct_loss_tangential(ring, sigma_of(ring), X, even_sum_and_block2(X), 1.0, terms).item<double>(),
              0.048, 0.005);
  // drift_norm "variation": a linear feature's violation over its own
  // gradient, |P⊥Aᵀw|² / |Aᵀw|² = 0.8 / 8 per term, whatever the states.
  const features::CtTerms by_variation{1.0, 1.0, 1.0, true};
  EXPECT_NEAR(features::ct_loss_tangential(ring, sigma_of(ring), X, even_sum_and_block2(X), 1.0, by_variation)
                  .item<double>(),
              0.1, 1e-12);
  EXPECT_LT(features::ct_loss_tangential(ring, sigma_of(ring), X, block_sums(X), 1.0, by_variation).item<double>(),
            1e-20);
  // Mixtures of the block sums (orthogonal: no cross-diffusion) are exact only
  // when the blocks share their eigenvalue: ξ1 + 0.5ξ2 and ξ1 − 2ξ2 cost
  // 2·0.0346 and 2·0.617 on the ring (Aᵀw = 1.6·1₁ + 0.2·1₂ and 1.6·1₁ − 0.8·1₂),
  // over k = 2: ≈ 0.65.
  auto mixtures = [&](const at::Tensor& X) {
    const at::Tensor xi = block_sums(X);
    return torch::stack({xi.select(1, 0) + 0.5 * xi.select(1, 1), xi.select(1, 0) - 2.0 * xi.select(1, 1)}, 1);
  };
  const auto shared = systems::Sde::from_options(io::load_config(path, {"system.drift.A.banded.diagonal=1.0"}).system, false);
  EXPECT_LT(features::ct_loss_tangential(shared, sigma_of(shared), X, mixtures(X), 1.0, terms).item<double>(), 1e-20);
  EXPECT_NEAR(features::ct_loss_tangential(ring, sigma_of(ring), X, mixtures(X), 1.0, terms).item<double>(), 0.65, 0.05);
}

// The tangential loss's inputs from the encoder's fused third-order jet
// against nested autograd, in float64: the coefficients, their x-gradients,
// the loss and its parameter gradients, on the 3-d system (linear drift,
// scalar σ) and on a cubic drift with a dense, correlated 3×2 σ (where the
// drift's Jacobian and the off-diagonal σσᵀ enter every term).
TEST(TangentialLoss, FusedJetMatchesNestedAutogradInFloat64) {
  const std::string path = test::source_path("experiments/features_3d.json");
  const auto linear = sde_3d();
  const auto cubic = systems::Sde::from_options(
      io::load_config(path, {"system.drift={\"type\":\"cubic\",\"theta\":0.7}",
                             "system.sigma={\"dense\":[[1.0,0.3],[0.2,0.8],[0.5,-0.4]]}"})
          .system,
      false);
  auto rel = [](const at::Tensor& a, const at::Tensor& b) {
    const double scale = b.abs().max().item<double>();
    return (a - b).abs().max().item<double>() / (scale > 0 ? scale : 1.0);
  };
  for (const auto* sde : {&linear, &cubic}) {
    for (bool by_variation : {false, true}) {
      SCOPED_TRACE(std::string(sde == &linear ? "linear" : "cubic") + (by_variation ? ", by variation" : ""));
      models::AutoencoderOptions ao;
      ao.n = 3;
      ao.k = 2;
      ao.encoder = {12, 7};
      ao.decoder = {6};
      ao.lower = {-0.5, 0.0, 0.0};
      ao.upper = {1.0, 1.0, 2.0};
      torch::manual_seed(5);
      models::FeatureAutoencoder model(ao);
      model->to(torch::kFloat64);
      const at::Tensor sigma = sigma_of(*sde);
      const at::Tensor X = (box(150, 3, 9) * torch::tensor({1.5, 1.0, 2.0}, torch::kFloat64) +
                            torch::tensor({-0.5, 0.0, 0.0}, torch::kFloat64))
                               .requires_grad_(true);
      const features::CtTerms terms{1.0, 1.0, 1.0, by_variation};
      auto params = model->parameters();
      const at::Tensor P = model->encode(X);
      const auto ref = features::tangential_terms_autograd(*sde, sigma, X, P, true);
      const at::Tensor lref = features::ct_loss_tangential(ref, sigma, 0.7, terms) + model->decode(P).pow(2).mean();
      auto gref = torch::autograd::grad({lref}, params, {}, /*retain_graph=*/true, false, /*allow_unused=*/true);
      at::Tensor Pj;
      const auto jet = features::tangential_terms_jet(*sde, sigma, X, model, &Pj);
      const at::Tensor ljet = features::ct_loss_tangential(jet, sigma, 0.7, terms) + model->decode(Pj).pow(2).mean();
      auto gjet = torch::autograd::grad({ljet}, params, {}, /*retain_graph=*/true, false, /*allow_unused=*/true);
      EXPECT_LT(rel(Pj, P), 1e-12);
      EXPECT_LT(rel(jet.co.a, ref.co.a), 1e-10);
      EXPECT_LT(rel(jet.co.drift, ref.co.drift), 1e-10);
      EXPECT_LT(rel(jet.co.advection, ref.co.advection), 1e-10);
      for (size_t i = 0; i < 2; ++i) {
        EXPECT_LT(rel(jet.co.grad[i], ref.co.grad[i]), 1e-10);
        EXPECT_LT(rel(jet.grad_a[i], ref.grad_a[i]), 1e-10);
        EXPECT_LT(rel(jet.grad_drift[i], ref.grad_drift[i]), 1e-10);
        EXPECT_LT(rel(jet.grad_advection[i], ref.grad_advection[i]), 1e-10);
      }
      EXPECT_GT(lref.item<double>(), 1e-3);  // a random encoder violates Assumption 1
      EXPECT_LT(std::abs(ljet.item<double>() - lref.item<double>()) / lref.item<double>(), 1e-10);
      // The old entry point is the autograd path.
      EXPECT_DOUBLE_EQ(features::ct_loss_tangential(*sde, sigma, X, P, 0.7, terms).item<double>(),
                       features::ct_loss_tangential(ref, sigma, 0.7, terms).item<double>());
      ASSERT_EQ(gref.size(), gjet.size());
      for (size_t i = 0; i < gref.size(); ++i) EXPECT_LT(rel(gjet[i], gref[i]), 1e-10) << "parameter " << i;
    }
  }
}

TEST(FeatureMetrics, InvariantToAffineReparametrisation) {
  torch::manual_seed(3);
  Eigen::MatrixXd R = Eigen::MatrixXd::Random(500, 2);
  Eigen::MatrixXd L(500, 2);
  // Learned = a nonlinear warp of an affine map of the truth: a nonzero error.
  for (int r = 0; r < 500; ++r) {
    L(r, 0) = 2 * R(r, 0) - R(r, 1) + 0.1 * std::sin(3 * R(r, 0));
    L(r, 1) = R(r, 1) + 0.5;
  }
  const auto e1 = features::representation_error(L, R);
  Eigen::Matrix2d M;
  M << 3, 1, -2, 0.5;
  Eigen::MatrixXd L2 = (L * M).rowwise() + Eigen::RowVector2d(10, -4);
  const auto e2 = features::representation_error(L2, R);
  EXPECT_GT(e1.pct, 0.5);
  EXPECT_NEAR(e1.pct, e2.pct, 1e-9 * e1.pct);
  for (int j = 0; j < 2; ++j) EXPECT_NEAR(e1.per_feature_pct[size_t(j)], e2.per_feature_pct[size_t(j)], 1e-9);
  // An exact affine image of the truth has zero error.
  Eigen::MatrixXd L3 = (R * M).rowwise() + Eigen::RowVector2d(1, 2);
  EXPECT_LT(features::representation_error(L3, R).pct, 1e-9);
  // Reconstruction: relative RMS in %.
  Eigen::VectorXd c = Eigen::VectorXd::Constant(4, 2.0), p = c;
  p[0] = 2.2;
  EXPECT_NEAR(features::reconstruction_error_pct(p, c), 100 * 0.2 / 4.0, 1e-12);
}

TEST(FeatureEncoder, TorchScriptRoundTrip) {
  models::AutoencoderOptions o;
  o.n = 3;
  o.k = 2;
  o.encoder = {16, 8};
  o.decoder = {8};
  o.lower = {0, 0, 0};
  o.upper = {1, 2, 1};
  torch::manual_seed(4);
  models::FeatureAutoencoder ae(o);
  ae->to(torch::kFloat64);
  auto dir = test::fresh_dir("encoder_roundtrip");
  const std::string path = (dir / "encoder.pt").string();
  models::export_encoder_torchscript(ae, path);
  at::Tensor X = box(50, 3, 5);
  at::Tensor P = ae->encode(X).detach();
  auto m = torch::jit::load(path);
  EXPECT_LT((m.forward({X}).toTensor() - P).abs().max().item<double>(), 1e-12);
  EXPECT_LT((m.get_method("decode")({P}).toTensor() - ae->decode(P).detach()).abs().max().item<double>(), 1e-12);
  EXPECT_EQ(m.attr("k").toInt(), 2);

  // As a feature map: values, autograd through forward, and the inverse.
  systems::TorchScriptFeatures f(path, 3, 2);
  Eigen::VectorXd x0(3);
  x0 << 0.3, 1.1, 0.6;
  Eigen::VectorXd p0 = f.value(x0);
  Eigen::VectorXd lifted = f.lift(p0);
  EXPECT_LT((f.value(lifted) - p0).norm(), 1e-8);
  at::Tensor Xr = X.clone().requires_grad_(true);
  EXPECT_TRUE(f.forward(Xr).requires_grad());
  EXPECT_THROW(systems::TorchScriptFeatures f4(path, 4, 2), InputError);  // n mismatch
  EXPECT_THROW(systems::TorchScriptFeatures f3(path, 3, 3), InputError);  // k mismatch

  if (std::system("/usr/bin/python3 -c 'import torch' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "python3 with torch not available; C++ round trip checked";
  std::ofstream(dir / "check.py") << "import sys, torch\n"
                                     "m = torch.jit.load(sys.argv[1])\n"
                                     "x = torch.tensor([[0.3, 1.1, 0.6]], dtype=torch.float64)\n"
                                     "print('%.12e %.12e' % tuple(m(x)[0].tolist()))\n";
  const std::string cmd = "/usr/bin/python3 " + (dir / "check.py").string() + " " + path + " > " +
                          (dir / "py.txt").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << test::read_text(dir / "py.txt");
  std::ifstream in(dir / "py.txt");
  double a = 0, b = 0;
  ASSERT_TRUE(in >> a >> b) << test::read_text(dir / "py.txt");
  EXPECT_NEAR(a, p0[0], 1e-10);
  EXPECT_NEAR(b, p0[1], 1e-10);
}

// pirl features end to end on a tiny config, then the exported encoder as the
// feature map of pirl reduce (closing the loop), and located input errors.
TEST(FeaturesCli, TinyRunThenReduceOnTheLearnedEncoder) {
  auto dir = test::fresh_dir("features_cli");
  auto cfg = test::read_json(test::source_path("experiments/features_3d.json"));
  cfg["autoencoder"]["grid_step"] = 0.1;
  cfg["autoencoder"]["epochs"] = 3;
  cfg["autoencoder"]["iterations"] = 5;
  cfg["autoencoder"]["batch"] = 200;
  cfg["autoencoder"]["encoder"] = {16};
  cfg["autoencoder"]["decoder"] = {16};
  cfg["autoencoder"]["restarts"] = 1;
  cfg["autoencoder"]["polish_steps"] = 20;  // the config's L-BFGS polish and refit, shortened
  cfg["autoencoder"]["polish_states"] = 400;
  cfg["autoencoder"]["refit_steps"] = 40;
  auto path = test::write_config(dir, "tiny.json", cfg);
  auto out = dir / "out";
  auto r = test::run_pirl({"features", path, "--out", out.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(out / "metrics.json");
  for (const char* key : {"representation_err_pct", "reconstruction_err_pct", "assumption1_spread", "train_s"}) {
    ASSERT_TRUE(m.contains(key)) << key;
    EXPECT_TRUE(std::isfinite(m[key].get<double>())) << key;
  }
  ASSERT_TRUE(m.contains("polish"));
  EXPECT_EQ(m["polish"]["iterations"].get<int64_t>(), 20);
  EXPECT_EQ(m["polish"]["states"].get<int64_t>(), 400);
  EXPECT_LT(m["polish"]["loss_after"].get<double>(), m["polish"]["loss_before"].get<double>());
  EXPECT_EQ(m["steps"].get<int64_t>(), 15);  // Adam steps; the polish's are counted apart
  ASSERT_TRUE(m.contains("refit"));
  EXPECT_LT(m["refit"]["rc_after"].get<double>(), m["refit"]["rc_before"].get<double>());
  EXPECT_EQ(m["steps"].get<int64_t>(), 15);
  for (const char* f : {"encoder.pt", "report.md", "loss_history.csv", "features.csv", "reduced_model.json"})
    EXPECT_TRUE(std::filesystem::exists(out / f)) << f;
  // Same seed, same encoder, whatever the thread count.
  auto r2 = test::run_pirl({"features", path, "--out", (dir / "out2").string(), "-q", "--threads", "2"});
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  EXPECT_EQ(test::read_text(out / "features.csv"), test::read_text(dir / "out2" / "features.csv"));

  // The learned encoder as a config's feature map, on a grid inside the
  // learned features' range (from features.csv: the xi_hat columns).
  auto red = cfg;
  {
    std::ifstream in(out / "features.csv");
    std::string line;
    std::getline(in, line);
    std::vector<double> lo(2, 1e300), hi(2, -1e300);
    while (std::getline(in, line)) {
      std::vector<double> v;
      std::stringstream ss(line);
      std::string cell;
      while (std::getline(ss, cell, ',')) v.push_back(std::stod(cell));
      for (int i = 0; i < 2; ++i) {
        lo[size_t(i)] = std::min(lo[size_t(i)], v[5 + size_t(i)]);  // x_1..3, xi_1..2, xi_hat_1..2
        hi[size_t(i)] = std::max(hi[size_t(i)], v[5 + size_t(i)]);
      }
    }
    for (int i = 0; i < 2; ++i) {
      const double a = lo[size_t(i)] + 0.3 * (hi[size_t(i)] - lo[size_t(i)]), b = hi[size_t(i)] - 0.3 * (hi[size_t(i)] - lo[size_t(i)]);
      red["grid"]["xi"][size_t(i)] = {{"values", {a, 0.5 * (a + b), b}}};
    }
  }
  red["features"] = {{"type", "torchscript"}, {"path", (out / "encoder.pt").string()}, {"k", 2}};
  red.erase("autoencoder");
  auto rp = test::write_config(dir, "reduce.json", red);
  auto rr = test::run_pirl({"reduce", rp, "--out", (dir / "reduce").string(), "-q"});
  ASSERT_EQ(rr.exit_code, 0) << rr.err;
  auto rm = test::read_json(dir / "reduce" / "metrics.json");
  EXPECT_EQ(rm["method"], "autograd");

  // Bad input: exit 2, located, nothing written.
  auto bad = cfg;
  bad["autoencoder"]["encoder"] = {16, 0};
  auto bp = test::write_config(dir, "bad.json", bad);
  auto rb = test::run_pirl_in_process({"features", bp, "--out", (dir / "bad").string(), "-q"});
  EXPECT_EQ(rb.exit_code, 2);
  EXPECT_NE(rb.err.find("autoencoder.encoder[1]"), std::string::npos) << rb.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "bad" / "metrics.json"));
  auto enc = red;
  enc["features"]["k"] = 3;
  enc["grid"]["xi"].push_back(enc["grid"]["xi"][0]);
  enc["cost"]["weights"] = {0.5, 0.5, 0.5};
  auto ep = test::write_config(dir, "bad_k.json", enc);
  auto re = test::run_pirl_in_process({"reduce", ep, "--out", (dir / "bad_k").string(), "-q"});
  EXPECT_EQ(re.exit_code, 2);
  EXPECT_NE(re.err.find("features.path"), std::string::npos) << re.err;
}

// features_3d.json at a tiny scale: a 0.1 grid, 8 steps of batch 200, an [8]
// encoder and decoder, one training (the config has 4 restarts).
nlohmann::json tiny_features_3d() {
  auto cfg = test::read_json(test::source_path("experiments/features_3d.json"));
  cfg["autoencoder"]["grid_step"] = 0.1;
  cfg["autoencoder"]["epochs"] = 2;
  cfg["autoencoder"]["iterations"] = 4;
  cfg["autoencoder"]["batch"] = 200;
  cfg["autoencoder"]["encoder"] = {8};
  cfg["autoencoder"]["decoder"] = {8};
  cfg["autoencoder"]["restarts"] = 1;
  cfg["autoencoder"]["polish_steps"] = 10;
  cfg["autoencoder"]["polish_states"] = 300;
  cfg["autoencoder"]["refit_steps"] = 20;
  return cfg;
}

// A features config with a sweep (the paper's architecture tables): one run
// per point, each the same as a single run with that point's values (and
// the settings bound to its value), and a comparison. --points runs some
// points only; --resume then keeps the finished ones and gathers them, and
// refuses a folder that holds another config's run.
TEST(FeaturesCli, SweepRunsEveryPointLikeASingleRun) {
  auto dir = test::fresh_dir("features_sweep");
  auto cfg = tiny_features_3d();
  cfg["sweep"] = {{"autoencoder.encoder", {{8}, {{"value", {8, 8}}, {"with", {{"autoencoder.polish_steps", 6}}}}}}};
  auto path = test::write_config(dir, "sweep.json", cfg);
  auto r = test::run_pirl({"features", path, "--out", (dir / "sweep").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "sweep" / "metrics.json");
  ASSERT_EQ(m["points"].size(), 2u);
  EXPECT_EQ(m["points"][1]["label"], "autoencoder.encoder=[8,8]");
  EXPECT_FALSE(m["points"][0].contains("with"));
  EXPECT_EQ(m["points"][1]["with"], nlohmann::json({{"autoencoder.polish_steps", 6}}));
  EXPECT_EQ(m["kept_points"], 0);
  for (const auto& p : m["points"]) {
    for (const char* key : {"representation_err_pct", "reconstruction_err_pct", "assumption1_spread", "train_s"})
      EXPECT_TRUE(p[key].is_number()) << key;
    EXPECT_TRUE(std::filesystem::exists(dir / "sweep" / p["dir"].get<std::string>() / "encoder.pt"));
  }
  auto c2 = test::read_json(dir / "sweep" / m["points"][1]["dir"].get<std::string>() / "config.resolved.json");
  EXPECT_EQ(c2["autoencoder"]["polish_steps"], 6);
  EXPECT_EQ(c2["sweep_point"], "autoencoder.encoder=[8,8]");
  const std::string csv = test::read_text(dir / "sweep" / "sweep.csv");
  EXPECT_NE(csv.find("representation_err_pct"), std::string::npos);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 3);  // header and two points
  EXPECT_NE(test::read_text(dir / "sweep" / "report.md").find("autoencoder.encoder=[8,8]: `autoencoder.polish_steps=6`"),
            std::string::npos);

  // The second point is what a single run with its value and settings gives.
  auto one = cfg;
  one.erase("sweep");
  one["autoencoder"]["encoder"] = {8, 8};
  one["autoencoder"]["polish_steps"] = 6;
  auto op = test::write_config(dir, "one.json", one);
  auto r1 = test::run_pirl({"features", op, "--out", (dir / "one").string(), "-q"});
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  auto m1 = test::read_json(dir / "one" / "metrics.json");
  EXPECT_EQ(m1["representation_err_pct"].get<double>(), m["points"][1]["representation_err_pct"].get<double>());
  EXPECT_EQ(m1["reconstruction_err_pct"].get<double>(), m["points"][1]["reconstruction_err_pct"].get<double>());

  // The points one at a time (as parallel processes would), then gathered.
  const std::string par = (dir / "par").string();
  for (const char* k : {"2", "1"}) {
    auto rp = test::run_pirl({"features", path, "--out", par, "-q", "--points", k});
    ASSERT_EQ(rp.exit_code, 0) << rp.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "par" / "metrics.json"));
  }
  auto rg = test::run_pirl({"features", path, "--out", par, "--resume"});
  ASSERT_EQ(rg.exit_code, 0) << rg.err;
  EXPECT_NE(rg.err.find("point 1/2: autoencoder.encoder=[8]: finished earlier, kept"), std::string::npos) << rg.err;
  EXPECT_NE(rg.err.find("point 2/2: autoencoder.encoder=[8,8]: finished earlier, kept"), std::string::npos) << rg.err;
  auto mg = test::read_json(dir / "par" / "metrics.json");
  EXPECT_EQ(mg["kept_points"], 2);
  for (size_t i = 0; i < 2; ++i)
    for (const char* key : {"representation_err_pct", "reconstruction_err_pct", "assumption1_spread"})
      EXPECT_EQ(mg["points"][i][key].get<double>(), m["points"][i][key].get<double>()) << key;

  // A finished point of another config is refused, not kept nor overwritten.
  auto rc = test::run_pirl({"features", path, "--out", par, "-q", "--resume", "--set", "autoencoder.refit_steps=21"});
  EXPECT_EQ(rc.exit_code, 2);
  EXPECT_NE(rc.err.find("holds a finished run that is not sweep point autoencoder.encoder=[8] (it differs in its "
                        "autoencoder section)"),
            std::string::npos)
      << rc.err;
  auto rn = test::run_pirl({"features", path, "--out", par, "-q", "--points", "3"});
  EXPECT_EQ(rn.exit_code, 2);
  EXPECT_NE(rn.err.find("--points: no point 3 (the sweep has points 1 to 2)"), std::string::npos) << rn.err;
  auto rs = test::run_pirl({"features", op, "--out", (dir / "one").string(), "-q", "--points", "1"});
  EXPECT_EQ(rs.exit_code, 2);
  EXPECT_NE(rs.err.find("--points: selects points of a sweep"), std::string::npos) << rs.err;
}

// Restarts: restart i trains with seed + i - 1 (restart 1 is the single run),
// the kept one has the smallest Assumption-1 spread, and encoder.pt and the
// metrics are that restart's.
TEST(FeaturesCli, RestartsKeepTheSmallestAssumptionOneSpread) {
  auto dir = test::fresh_dir("features_restarts");
  auto cfg = tiny_features_3d();
  auto single = test::write_config(dir, "single.json", cfg);
  cfg["autoencoder"]["restarts"] = 3;
  auto multi = test::write_config(dir, "multi.json", cfg);
  auto r1 = test::run_pirl({"features", single, "--out", (dir / "one").string(), "-q"});
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  auto r3 = test::run_pirl({"features", multi, "--out", (dir / "three").string(), "-q"});
  ASSERT_EQ(r3.exit_code, 0) << r3.err;
  auto m1 = test::read_json(dir / "one" / "metrics.json");
  auto m3 = test::read_json(dir / "three" / "metrics.json");
  ASSERT_EQ(m3["restarts"].size(), 3u);
  EXPECT_EQ(m1["restarts"].size(), 1u);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(m3["restarts"][i]["seed"].get<int>(), 1 + i);
  EXPECT_EQ(m3["restarts"][0]["representation_err_pct"].get<double>(), m1["representation_err_pct"].get<double>());
  const int kept = m3["restart_kept"].get<int>();
  ASSERT_TRUE(kept >= 1 && kept <= 3) << kept;
  for (const auto& x : m3["restarts"])
    EXPECT_LE(m3["restarts"][kept - 1]["assumption1_spread"].get<double>(), x["assumption1_spread"].get<double>());
  EXPECT_EQ(m3["assumption1_spread"].get<double>(), m3["restarts"][kept - 1]["assumption1_spread"].get<double>());
  EXPECT_EQ(m3["representation_err_pct"].get<double>(), m3["restarts"][kept - 1]["representation_err_pct"].get<double>());
  // The decoder refit is the kept restart's alone (it leaves the features
  // and so the ranking as they are): only that entry has a reconstruction
  // error after it, and it is the run's. Restart 1 is the single run.
  for (int i = 0; i < 3; ++i)
    EXPECT_EQ(m3["restarts"][i].contains("reconstruction_after_refit_pct"), i + 1 == kept) << i;
  EXPECT_EQ(m3["reconstruction_err_pct"].get<double>(),
            m3["restarts"][kept - 1]["reconstruction_after_refit_pct"].get<double>());
  EXPECT_EQ(m1["reconstruction_err_pct"].get<double>(), m1["restarts"][0]["reconstruction_after_refit_pct"].get<double>());
  EXPECT_EQ(m3["restarts"][0]["reconstruction_err_pct"].get<double>(),
            m1["restarts"][0]["reconstruction_err_pct"].get<double>());
  EXPECT_NE(m1["restarts"][0]["reconstruction_err_pct"].get<double>(), m1["reconstruction_err_pct"].get<double>());
  if (kept == 1) {
    EXPECT_EQ(m3["reconstruction_err_pct"].get<double>(), m1["reconstruction_err_pct"].get<double>());
  }
  EXPECT_EQ(m3["refit"]["steps"].get<int64_t>(), m1["refit"]["steps"].get<int64_t>());
  double train = 0;
  for (const auto& x : m3["restarts"]) train += x["train_s"].get<double>();
  EXPECT_NEAR(m3["train_s"].get<double>(), train, 1e-9);
  // Each restart kept its checkpoints in a folder of its own.
  for (int i = 1; i <= 3; ++i) EXPECT_TRUE(std::filesystem::exists(dir / "three" / ("restart_" + std::to_string(i)) / "checkpoint.pt"));
  EXPECT_NE(test::read_text(dir / "three" / "report.md").find("(kept)"), std::string::npos);
  // A resumed run retrains nothing and keeps the same restart. Each
  // restart's train_s is still its training's: the checkpoint records the
  // Adam and polish seconds, and the resumed invocation adds only its own
  // (loading, before the skipped phases), which is less than its wall time.
  const auto before_resume = std::chrono::steady_clock::now();
  auto rr = test::run_pirl({"features", multi, "--out", (dir / "three").string(), "-q", "--resume"});
  const double resume_wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - before_resume).count();
  ASSERT_EQ(rr.exit_code, 0) << rr.err;
  auto mr = test::read_json(dir / "three" / "metrics.json");
  EXPECT_EQ(mr["restart_kept"].get<int>(), kept);
  EXPECT_EQ(mr["representation_err_pct"].get<double>(), m3["representation_err_pct"].get<double>());
  EXPECT_FALSE(mr.contains("train_s_lacks_earlier_adam"));
  for (int i = 0; i < 3; ++i) {
    const double fresh = m3["restarts"][i]["train_s"].get<double>(), resumed = mr["restarts"][i]["train_s"].get<double>();
    EXPECT_GE(resumed, fresh) << "restart " << i + 1;
    EXPECT_LT(resumed - fresh, resume_wall) << "restart " << i + 1;
  }
}

}  // namespace
}  // namespace pirl
