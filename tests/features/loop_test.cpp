// Closing the loop: the learned decoder as a cost (its clamped domain, the
// samplers' table against finite differences), as the PINN's terminal cost
// (jet and TorchScript export), the state evaluation that compares a
// pipeline with the ground truth at states x, and `pirl features` with
// autoencoder.pipeline end to end.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>
#include <torch/script.h>
#include <torch/torch.h>

#include "core/device.hpp"
#include "core/error.hpp"
#include "io/config.hpp"
#include "features/learn.hpp"
#include "models/autoencoder.hpp"
#include "models/field.hpp"
#include "reference/exact_solution.hpp"
#include "sampling/sampler.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"
#include "training/state_eval.hpp"
#include "training/train.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

RunContext quiet(uint64_t seed, int threads = 2) {
  RunContext c;
  c.seed = seed;
  c.threads = threads;
  c.progress = false;
  static std::ostringstream sink;
  c.log = &sink;
  return c;
}

// A random autoencoder (n = 3, k = 2, tanh) exported with a ξ̂ range.
std::string export_random_decoder(const std::filesystem::path& dir, const std::vector<double>& lo,
                                  const std::vector<double>& hi, bool with_range = true) {
  models::AutoencoderOptions o;
  o.n = 3;
  o.k = 2;
  o.encoder = {8};
  o.decoder = {12, 6};
  o.lower = {-1, -1, -1};
  o.upper = {1, 1, 1};
  torch::manual_seed(11);
  models::FeatureAutoencoder ae(o);
  ae->to(torch::kFloat64);
  const std::string path = (dir / (with_range ? "encoder.pt" : "encoder_norange.pt")).string();
  if (with_range)
    models::export_encoder_torchscript(ae, path, lo, hi);
  else
    models::export_encoder_torchscript(ae, path);
  return path;
}

systems::CostSpec decoder_spec(const std::string& path) {
  systems::CostSpec s;
  s.kind = systems::CostSpec::Kind::decoder;
  s.path = path;
  return s;
}

// r̂ = decode(ξ) inside the box the decoder was fitted on, and the value at
// the clamping box's edge beyond it (half a box width past the data).
TEST(DecoderCost, MatchesDecodeInsideAndIsConstantBeyondItsClampingBox) {
  auto dir = test::fresh_dir("decoder_cost");
  const auto path = export_random_decoder(dir, {-1.0, 0.0}, {1.0, 2.0});
  systems::FeatureCost cost(decoder_spec(path));
  ASSERT_NE(cost.decoder(), nullptr);
  EXPECT_EQ(cost.dim(), 2);
  auto m = torch::jit::load(path);
  torch::manual_seed(3);
  at::Tensor XI = torch::rand({40, 2}, torch::kFloat64) * torch::tensor({2.0, 2.0}, torch::kFloat64) -
                  torch::tensor({1.0, 0.0}, torch::kFloat64);
  at::Tensor ts = m.get_method("decode")({XI}).toTensor();
  at::Tensor ours = cost.running_torch(XI);
  EXPECT_LT((ts - ours).abs().max().item<double>(), 1e-12);
  for (int r = 0; r < 40; ++r) {
    Eigen::Vector2d xi(XI[r][0].item<double>(), XI[r][1].item<double>());
    EXPECT_NEAR(cost.running(xi), ts[r][0].item<double>(), 1e-12);
    EXPECT_EQ(cost.terminal(xi), cost.running(xi));  // the learned c(x) serves as both
  }
  // Clamping box: [-2, 2] x [-1, 3].
  const auto& d = *cost.decoder();
  EXPECT_NEAR(d.clamp_lo()[0], -2.0, 1e-15);
  EXPECT_NEAR(d.clamp_hi()[1], 3.0, 1e-15);
  Eigen::Vector2d far(10.0, -7.0), edge(2.0, -1.0);
  EXPECT_EQ(cost.running(far), d.net(edge));
  EXPECT_NE(cost.running(far), d.net(far));
}

TEST(DecoderCost, NeedsTheExportedRangeAndADecodeMethod) {
  auto dir = test::fresh_dir("decoder_cost_bad");
  const auto path = export_random_decoder(dir, {}, {}, /*with_range=*/false);
  try {
    systems::FeatureCost cost(decoder_spec(path));
    FAIL() << "a decoder without xi_lower / xi_upper was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("xi_lower"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("cost.path"), std::string::npos) << e.what();
  }
  const auto good = export_random_decoder(dir, {0.0, 0.0}, {1.0, 1.0});
  EXPECT_THROW(systems::DecoderNet::load(good, 3, "cost.path"), InputError);  // k mismatch
  EXPECT_NO_THROW(systems::DecoderNet::load(good, 2, "cost.path"));
}

// Uniform states of [0, 1]^3 (seeded) with the Fig. 6 cost
// c = ½(x1 + x2)² + ½x3².
features::FeaturesData box_data_3d(int64_t N, uint64_t seed) {
  torch::manual_seed(seed);
  features::FeaturesData data;
  data.train = tensor_to_matrix(torch::rand({N, 3}, torch::kFloat64));
  data.c_train = 0.5 * (data.train.col(0) + data.train.col(1)).array().square() + 0.5 * data.train.col(2).array().square();
  return data;
}

models::AutoencoderOptions small_autoencoder() {
  models::AutoencoderOptions ao;
  ao.n = 3;
  ao.k = 2;
  ao.encoder = {8};
  ao.decoder = {16};
  ao.lower = {0, 0, 0};
  ao.upper = {1, 1, 1};
  return ao;
}

// small_autoencoder() initialised from torch's generator seeded with `seed`:
// two calls with one seed give the same network.
models::FeatureAutoencoder seeded_autoencoder(uint64_t seed) {
  torch::manual_seed(seed);
  return models::FeatureAutoencoder(small_autoencoder());
}

// An L-BFGS decoder refit of `steps` iterations on `states` training states.
features::FeaturesOptions lbfgs_refit(int64_t steps, int64_t states) {
  features::FeaturesOptions o;
  o.refit_steps = steps;
  o.refit_optimizer = features::RefitOptimizer::lbfgs;
  o.refit_states = states;
  return o;
}

std::vector<at::Tensor> encoder_copy(models::FeatureAutoencoder& ae) {
  std::vector<at::Tensor> out;
  for (const auto& p : ae->encoder()->parameters()) out.push_back(p.detach().clone());
  return out;
}

void expect_encoder_unchanged(models::FeatureAutoencoder& ae, const std::vector<at::Tensor>& before) {
  auto after = ae->encoder()->parameters();
  ASSERT_EQ(after.size(), before.size());
  for (size_t i = 0; i < after.size(); ++i) EXPECT_TRUE(torch::equal(after[i], before[i])) << "encoder tensor " << i;
}

// The refit trains the decoder alone: the encoder (the features) is
// untouched, and L_RC falls.
TEST(DecoderRefit, FitsTheDecoderAloneAndLowersTheReconstructionLoss) {
  models::FeatureAutoencoder ae = seeded_autoencoder(2);
  const auto data = box_data_3d(2000, 2);
  const auto before = encoder_copy(ae);
  features::FeaturesOptions o;
  o.batch = 200;
  o.refit_steps = 300;
  o.refit_lr = 1e-2;
  auto s = features::refit_decoder(ae, o, data, quiet(1));
  EXPECT_EQ(s.steps, 300);
  EXPECT_LT(s.rc_after, 0.5 * s.rc_before);
  expect_encoder_unchanged(ae, before);
}

// The L-BFGS refit (full batch on a subset) fits the same decoder far
// better than Adam does in the same number of steps, and also leaves the
// encoder alone. The encoder is random, so the fit's floor is what its two
// features keep of c; both runs start from the same decoder.
TEST(DecoderRefit, LbfgsFitsBelowAdamInTheSameSteps) {
  const auto data = box_data_3d(2000, 2);
  features::FeaturesOptions o;
  o.batch = 200;
  o.refit_steps = 200;
  o.refit_lr = 1e-2;
  models::FeatureAutoencoder adam = seeded_autoencoder(2);
  models::FeatureAutoencoder lbfgs = seeded_autoencoder(2);
  const auto before = encoder_copy(lbfgs);
  const auto sa = features::refit_decoder(adam, o, data, quiet(1));
  o.refit_optimizer = features::RefitOptimizer::lbfgs;
  o.refit_states = 1500;  // a subset: the summary's L_RC is over all 2000 training states
  const auto sl = features::refit_decoder(lbfgs, o, data, quiet(1));
  EXPECT_EQ(sl.steps, 200);
  EXPECT_DOUBLE_EQ(sl.rc_before, sa.rc_before);
  EXPECT_LT(sl.rc_after, 0.5 * sa.rc_after) << "adam " << sa.rc_after << ", lbfgs " << sl.rc_after;
  expect_encoder_unchanged(lbfgs, before);
}

// The L-BFGS refit runs in float64 (a float32 L_RC near its minimum is at
// its rounding floor, where the line searches stop short: features_3d's
// refit stopped at 5.2e-6 or 9.3e-6 depending on rounding elsewhere, 2.6e-6
// in float64): a float32 model fits as well as its float64 copy, and its
// decoder is float32 again afterwards.
TEST(DecoderRefit, LbfgsFitsAFloat32ModelAsWellAsItsFloat64Copy) {
  const auto data = box_data_3d(2000, 2);
  features::FeaturesOptions o = lbfgs_refit(200, 1500);
  models::FeatureAutoencoder f32 = seeded_autoencoder(2);
  models::FeatureAutoencoder f64 = seeded_autoencoder(2);
  f64->to(torch::kDouble);
  const auto s32 = features::refit_decoder(f32, o, data, quiet(1));
  const auto s64 = features::refit_decoder(f64, o, data, quiet(1));
  for (const auto& p : f32->decoder()->parameters()) EXPECT_EQ(p.scalar_type(), torch::kFloat);
  for (const auto& p : f64->decoder()->parameters()) EXPECT_EQ(p.scalar_type(), torch::kDouble);
  EXPECT_LT(s64.rc_after, 0.2 * s64.rc_before);
  // The two runs start 1e-7 apart (the float32 encoding) and part slowly.
  EXPECT_LT(s32.rc_after, 1.01 * s64.rc_after) << "float32 " << s32.rc_after << ", float64 " << s64.rc_after;
}

// |G w - b| / (|G| |w|) of the ridge normal equations G w = b of the
// decoder's output layer w on states X with costs c (OutputProjection's:
// A = [H, 1], H the hidden activations, G = A'A/N + ridge I with ridge =
// 1e-12 times the mean diagonal of A'A/N, b = A'c/N). Float64 models.
double normal_residual(models::FeatureAutoencoder& ae, const Eigen::MatrixXd& states, const Eigen::VectorXd& costs) {
  torch::NoGradGuard ng;
  const at::Tensor X =
      torch::from_blob(const_cast<double*>(states.data()), {states.cols(), states.rows()}, torch::kDouble)
          .t()
          .contiguous();
  const at::Tensor C = torch::from_blob(const_cast<double*>(costs.data()), {costs.size(), 1}, torch::kDouble).clone();
  const auto& layers = ae->decoder()->layers();
  const at::Tensor h = ae->decoder()->hidden(ae->encode(X));
  const double n = double(h.size(0));
  const at::Tensor A = torch::cat({h, torch::ones({h.size(0), 1}, h.options())}, 1);
  at::Tensor G = A.t().mm(A) / n;
  G.diagonal().add_(1e-12 * G.diagonal().mean().item<double>());
  const at::Tensor w = torch::cat({layers.back()->weight.t(), layers.back()->bias.reshape({1, 1})}, 0);
  return ((G.mm(w) - A.t().mm(C) / n).norm() / (G.norm() * w.norm())).item<double>();
}

// The varpro refit (variable projection): L-BFGS moves the decoder's hidden
// layers, and every evaluation first solves the output layer by ridge least
// squares on the hidden activations: (A'A/N + ridge I) w = A'C/N, with
// A = [H, 1] and ridge = 1e-12 times the mean diagonal of A'A/N. So it ends
// at that solution for its final hidden layers: the normal equations hold
// to a backward-stable solve's residual, c·eps·|G||w| (eps = 2.2e-16,
// c ~ the 17 unknowns), and 1e-12 allows for summing A'A in another order.
// The joint L-BFGS fit, from the same start and in as many iterations, ends
// elsewhere and fits worse. Neither the encoder nor the decoder's dtype moves.
TEST(DecoderRefit, VarproEndsAtTheLeastSquaresOutputLayerAndFitsBelowTheJointFit) {
  const auto data = box_data_3d(2000, 2);
  features::FeaturesOptions o = lbfgs_refit(200, 2000);  // every training state: the projection's states
  models::FeatureAutoencoder joint = seeded_autoencoder(2), vp = seeded_autoencoder(2);
  joint->to(torch::kDouble);
  vp->to(torch::kDouble);
  const auto before = encoder_copy(vp);
  const auto sj = features::refit_decoder(joint, o, data, quiet(1));
  o.refit_optimizer = features::RefitOptimizer::varpro;
  const auto sv = features::refit_decoder(vp, o, data, quiet(1));
  expect_encoder_unchanged(vp, before);
  for (const auto& p : vp->decoder()->parameters()) EXPECT_EQ(p.scalar_type(), torch::kDouble);
  EXPECT_DOUBLE_EQ(sv.rc_before, sj.rc_before);
  const double rv = normal_residual(vp, data.train, data.c_train), rj = normal_residual(joint, data.train, data.c_train);
  EXPECT_LT(rv, 1e-12) << "varpro " << rv << ", joint " << rj;
  EXPECT_GT(rj, 1e3 * rv) << "varpro " << rv << ", joint " << rj;
  EXPECT_LT(sv.rc_after, sj.rc_after) << "varpro " << sv.rc_after << ", joint " << sj.rc_after;
}

// Gradients left on the decoder by the training (float32 here) change
// nothing: the refit's float64 copy starts without them. (LibTorch's
// Module::to converts no gradient and zero_grad zeroes one in place, so a
// leftover float32 gradient rounded every refit gradient to float32, and a
// fresh run's refit differed from a resumed run's.)
TEST(DecoderRefit, LeftoverFloat32GradientsChangeNothing) {
  const auto data = box_data_3d(1000, 3);
  features::FeaturesOptions o = lbfgs_refit(100, 1000);
  models::FeatureAutoencoder clean = seeded_autoencoder(2);
  models::FeatureAutoencoder trained = seeded_autoencoder(2);
  const at::Tensor X = torch::rand({64, 3});
  trained->decode(trained->encode(X)).pow(2).mean().backward();
  for (const auto& p : trained->decoder()->parameters()) ASSERT_TRUE(p.grad().defined());
  const auto sc = features::refit_decoder(clean, o, data, quiet(1));
  const auto st = features::refit_decoder(trained, o, data, quiet(1));
  EXPECT_EQ(st.rc_after, sc.rc_after);
  auto pc = clean->decoder()->parameters(), pt = trained->decoder()->parameters();
  ASSERT_EQ(pc.size(), pt.size());
  for (size_t i = 0; i < pc.size(); ++i) EXPECT_TRUE(torch::equal(pc[i], pt[i])) << "decoder tensor " << i;
}

// Several starts of the L-BFGS refit: the first is the one-start fit, bit for
// bit; the others begin from jittered copies of the trained decoder and end
// elsewhere; the decoder kept is the start with the lowest L_RC on the refit
// states (here all training states, in float64, so rc_after is that L_RC).
TEST(DecoderRefit, SeveralStartsKeepTheLowestTrainingLoss) {
  const auto data = box_data_3d(1000, 3);
  features::FeaturesOptions o = lbfgs_refit(60, 1000);
  models::FeatureAutoencoder one = seeded_autoencoder(2);
  one->to(torch::kDouble);
  models::FeatureAutoencoder many = seeded_autoencoder(2);
  many->to(torch::kDouble);
  const auto before = encoder_copy(many);
  const auto s1 = features::refit_decoder(one, o, data, quiet(1));
  o.refit_starts = 4;
  o.refit_jitter = 0.5;
  const auto s4 = features::refit_decoder(many, o, data, quiet(1));
  ASSERT_EQ(s1.start_rc.size(), 1u);
  ASSERT_EQ(s4.start_rc.size(), 4u);
  EXPECT_EQ(s4.start_rc[0], s1.start_rc[0]);
  EXPECT_EQ(s1.rc_after, s1.start_rc[0]);
  const auto lowest = std::min_element(s4.start_rc.begin(), s4.start_rc.end());
  EXPECT_EQ(s4.start_kept, 1 + (lowest - s4.start_rc.begin()));
  EXPECT_NEAR(s4.rc_after, *lowest, 1e-12 * *lowest);
  EXPECT_LE(s4.rc_after, s1.rc_after);
  // The jittered starts end in other places than the first.
  for (size_t i = 1; i < 4; ++i) EXPECT_NE(s4.start_rc[i], s4.start_rc[0]) << "start " << i + 1;
  EXPECT_LE(s4.steps, 4 * o.refit_steps);
  expect_encoder_unchanged(many, before);
}

// The features of many states are evaluated in chunks (features::encode and
// decode): the same values as one batch, to float32 rounding.
TEST(FeatureEval, ChunkedEncodeAndDecodeMatchOneBatch) {
  torch::manual_seed(4);
  models::FeatureAutoencoder ae(small_autoencoder());
  const auto data = box_data_3d(20000, 5);  // a few chunks and a partial one
  const Eigen::MatrixXd xi = features::encode(ae, data.train);
  const Eigen::VectorXd r = features::decode(ae, xi);
  torch::NoGradGuard g;
  const auto xi1 = ae->encode(matrix_to_tensor(data.train, torch::TensorOptions().dtype(torch::kFloat))).to(torch::kDouble);
  ASSERT_EQ(xi.rows(), xi1.size(0));
  ASSERT_EQ(xi.cols(), xi1.size(1));
  double d = 0.0, dr = 0.0;
  const auto r1 = ae->decode(xi1.to(torch::kFloat)).to(torch::kDouble);
  for (int64_t i = 0; i < xi1.size(0); ++i) {
    for (int64_t j = 0; j < xi1.size(1); ++j) d = std::max(d, std::abs(xi(i, j) - xi1[i][j].item<double>()));
    dr = std::max(dr, std::abs(r(i) - r1[i][0].item<double>()));
  }
  EXPECT_LT(d, 1e-5);
  EXPECT_LT(dr, 1e-5);
}

// The polish tests' system (features_3d's) and a small network with 30 Adam
// steps before the polish.
systems::Sde polish_sde() {
  auto cfg = io::load_config(test::source_path("experiments/features_3d.json"));
  return systems::Sde::from_options(cfg.system, false);
}

features::FeaturesOptions tiny_polish_options() {
  features::FeaturesOptions o;
  o.encoder = {8};
  o.decoder = {16};
  o.lower = {0, 0, 0};
  o.upper = {1, 1, 1};
  o.w_rc = 2;
  o.w_unit = 1;
  o.w_split = 1;
  o.epochs = 3;
  o.iterations = 10;
  o.batch = 150;
  o.lr = 1e-2;
  o.lr_final = 1e-2;
  return o;
}

// The polish (L-BFGS on the whole loss after Adam) lowers the loss of its
// states, appends its rows to the history, is reproducible from the seed,
// and leaves the Adam phase as it was.
TEST(FeaturePolish, LowersTheLossAfterAdamReproducibly) {
  const auto sde = polish_sde();
  const auto data = box_data_3d(1500, 4);
  features::FeaturesOptions o = tiny_polish_options();
  const auto adam = features::train_features(sde, o, data, quiet(3, 1));
  o.polish_steps = 40;
  o.polish_states = 600;
  const auto a = features::train_features(sde, o, data, quiet(3, 1));
  const auto b = features::train_features(sde, o, data, quiet(3, 1));
  EXPECT_EQ(a.steps, 30);
  EXPECT_EQ(a.polish_steps, 40);
  ASSERT_EQ(a.history.size(), 30u + 2u);  // a row per 20-iteration chunk
  for (size_t i = 0; i < 30; ++i) EXPECT_EQ(a.history[i], adam.history[i]) << "Adam step " << i + 1;
  EXPECT_DOUBLE_EQ(a.history.back()[0], 70.0);
  EXPECT_GT(a.polish_before, 0.0);
  EXPECT_LT(a.history.back()[1], 0.5 * a.polish_before)
      << "polish: " << a.polish_before << " -> " << a.history.back()[1];
  auto pa = a.model->parameters(), pb = b.model->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;

  // polish_w_rc weighs L_RC in the polish alone: the Adam rows are unchanged,
  // and the polish starts from the same L_RC and L_CT with the loss
  // polish_w_rc·L_RC + L_CT, which ends with a smaller L_CT.
  o.polish_w_rc = 0.2;
  const auto w = features::train_features(sde, o, data, quiet(3, 1));
  for (size_t i = 0; i < 30; ++i) EXPECT_EQ(w.history[i], adam.history[i]) << "Adam step " << i + 1;
  EXPECT_LT(w.polish_before, a.polish_before);  // 0.2·L_RC + L_CT < 2·L_RC + L_CT at the same parameters
  EXPECT_LT(w.history.back()[3], a.history.back()[3])
      << "L_CT after the polish: w_RC 0.2 " << w.history.back()[3] << ", w_RC 2 " << a.history.back()[3];
  o.polish_w_rc = 2;  // = w_rc: the run without it, bit for bit
  const auto same = features::train_features(sde, o, data, quiet(3, 1));
  auto ps = same.model->parameters();
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], ps[i])) << "parameter " << i;

  // polish_dtype "float64" on a float32 run: the same Adam rows, a polish in
  // float64 (its loss before the polish is the float32 model's, widened), and
  // a float32 model afterwards, reproducibly.
  o.polish_dtype = FloatType::float64;
  const auto wide = features::train_features(sde, o, data, quiet(3, 1));
  const auto wide2 = features::train_features(sde, o, data, quiet(3, 1));
  for (size_t i = 0; i < 30; ++i) EXPECT_EQ(wide.history[i], adam.history[i]) << "Adam step " << i + 1;
  EXPECT_NEAR(wide.polish_before, a.polish_before, 1e-5 * a.polish_before);
  EXPECT_NE(wide.polish_before, a.polish_before);  // evaluated in float64
  EXPECT_LT(wide.history.back()[1], 0.5 * wide.polish_before);
  auto pw = wide.model->parameters(), pw2 = wide2.model->parameters();
  for (size_t i = 0; i < pw.size(); ++i) {
    EXPECT_EQ(pw[i].scalar_type(), torch::kFloat) << "parameter " << i;
    EXPECT_TRUE(torch::equal(pw[i], pw2[i])) << "parameter " << i;
  }
}

// polish_decoder_every: the decoder alone is fitted between polish chunks.
// A fit at the polish's end only (every = polish_steps) leaves the encoder of
// the polish without it bit for bit and lowers L_RC on the polish states from
// the polish's own end value, and with three starts to at most the one
// start's; fits every chunk are reproducible, each lowers L_RC, and the last
// one is the history's final L_RC.
TEST(FeaturePolish, DecoderFitsLowerTheMisfitTheEncoderSees) {
  const auto sde = polish_sde();
  const auto data = box_data_3d(1500, 4);
  features::FeaturesOptions o = tiny_polish_options();
  o.polish_steps = 40;
  o.polish_states = 600;
  o.polish_dtype = FloatType::float64;
  auto plain = features::train_features(sde, o, data, quiet(3, 1));
  EXPECT_TRUE(plain.polish_decoder_rc.empty());

  o.polish_decoder_every = 40;
  o.polish_decoder_steps = 100;
  auto end = features::train_features(sde, o, data, quiet(3, 1));
  ASSERT_EQ(end.polish_decoder_rc.size(), 1u);
  EXPECT_DOUBLE_EQ(end.polish_decoder_rc[0][0], 70.0);
  const double rc_plain = plain.history.back()[2];
  EXPECT_NEAR(end.polish_decoder_rc[0][1], rc_plain, 1e-6 * rc_plain);  // the same model, by encode rather than the jet
  EXPECT_LT(end.polish_decoder_rc[0][2], 0.9 * rc_plain);
  EXPECT_NEAR(end.history.back()[2], end.polish_decoder_rc[0][2], 1e-6 * rc_plain);
  EXPECT_DOUBLE_EQ(end.history.back()[3], plain.history.back()[3]);  // L_CT: the encoder alone
  auto pe = end.model->encoder()->parameters(), pp = plain.model->encoder()->parameters();
  ASSERT_EQ(pe.size(), pp.size());
  for (size_t i = 0; i < pe.size(); ++i) EXPECT_TRUE(torch::equal(pe[i], pp[i])) << "encoder parameter " << i;

  // Three starts (the first from the decoder as it is, as above) keep the best.
  o.polish_decoder_starts = 3;
  auto three = features::train_features(sde, o, data, quiet(3, 1));
  ASSERT_EQ(three.polish_decoder_rc.size(), 1u);
  EXPECT_EQ(three.polish_decoder_rc[0][1], end.polish_decoder_rc[0][1]);
  EXPECT_LE(three.polish_decoder_rc[0][2], end.polish_decoder_rc[0][2]);
  auto p3 = three.model->encoder()->parameters();
  for (size_t i = 0; i < pe.size(); ++i) EXPECT_TRUE(torch::equal(p3[i], pp[i])) << "encoder parameter " << i;
  o.polish_decoder_starts = 1;

  o.polish_decoder_every = 20;
  const auto a = features::train_features(sde, o, data, quiet(3, 1));
  const auto b = features::train_features(sde, o, data, quiet(3, 1));
  ASSERT_EQ(a.polish_decoder_rc.size(), 2u);
  EXPECT_EQ(a.polish_decoder_rc, b.polish_decoder_rc);
  for (const auto& f : a.polish_decoder_rc) EXPECT_LT(f[2], f[1]) << "the fit after step " << f[0];
  EXPECT_NEAR(a.history.back()[2], a.polish_decoder_rc.back()[2], 1e-6 * a.polish_decoder_rc.back()[2]);
  auto pa = a.model->parameters(), pb = b.model->parameters();
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;
}

// polish_project: every polish evaluation solves the decoder's output layer
// by ridge least squares on the polish states' hidden activations (the
// varpro refit's OutputProjection), and L-BFGS moves the encoder and the
// decoder's hidden layers. So the polish ends on the normal equations of its
// own states (to a solve's residual, as the refit's test), where the joint
// polish from the same Adam phase is far off them; it starts below the joint
// polish (the first evaluation already solves the output layer) and fits its
// states' cost better at the end; it is reproducible; and the Adam phase is
// the same.
TEST(FeaturePolish, ProjectedPolishEndsOnTheLeastSquaresOutputLayer) {
  const auto sde = polish_sde();
  auto data = box_data_3d(1500, 4);
  features::FeaturesOptions o = tiny_polish_options();
  o.dtype = FloatType::float64;
  o.polish_steps = 40;
  o.polish_states = 512;
  o.polish_sampling = features::PolishSampling::sobol;
  data.polish = features::sobol_box_states(o, 3, 512, 3);
  data.c_polish =
      0.5 * (data.polish.col(0) + data.polish.col(1)).array().square() + 0.5 * data.polish.col(2).array().square();
  const auto joint = features::train_features(sde, o, data, quiet(3, 1));
  o.polish_project = true;
  const auto a = features::train_features(sde, o, data, quiet(3, 1));
  const auto b = features::train_features(sde, o, data, quiet(3, 1));
  ASSERT_EQ(a.history.size(), 30u + 2u);
  for (size_t i = 0; i < 30; ++i) EXPECT_EQ(a.history[i], joint.history[i]) << "Adam step " << i + 1;
  EXPECT_LT(a.polish_before, joint.polish_before);
  auto ae = a.model, je = joint.model;
  for (const auto& p : ae->parameters()) EXPECT_EQ(p.scalar_type(), torch::kDouble);
  const double ra = normal_residual(ae, data.polish, data.c_polish);
  const double rj = normal_residual(je, data.polish, data.c_polish);
  EXPECT_LT(ra, 1e-12) << "projected " << ra << ", joint " << rj;
  EXPECT_GT(rj, 1e3 * ra) << "projected " << ra << ", joint " << rj;
  // Here 1.4e-6 against 1.9e-3, on each instruction set of the jet.
  EXPECT_LT(a.history.back()[2], 1e-2 * joint.history.back()[2])
      << "L_RC after the polish: projected " << a.history.back()[2] << ", joint " << joint.history.back()[2];
  EXPECT_LT(a.history.back()[1], 0.5 * a.polish_before);
  auto pa = a.model->parameters(), pb = b.model->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;
}

// sobol_box_states: a scrambled Sobol set in the box. Each 1-D projection of
// its first 2^m points is stratified, one point in each of 2^m equal cells
// (the net property, which a scramble with a unit diagonal keeps); the set
// is reproducible from the seed; and it estimates the mean of a smooth
// function far inside a uniform random sample's standard error.
TEST(SobolStates, StratifiedSeededAndFarMoreAccurateThanRandomStates) {
  features::FeaturesOptions o;
  o.lower = {0, -1, 2};
  o.upper = {1, 1, 5};
  const Eigen::MatrixXd X = features::sobol_box_states(o, 3, 1024, 7);
  ASSERT_EQ(X.rows(), 1024);
  ASSERT_EQ(X.cols(), 3);
  for (int j = 0; j < 3; ++j) {
    std::vector<int> cells(1024, 0);
    for (int64_t r = 0; r < X.rows(); ++r) {
      const double u = (X(r, j) - o.lower[size_t(j)]) / (o.upper[size_t(j)] - o.lower[size_t(j)]);
      ASSERT_GE(u, 0.0);
      ASSERT_LT(u, 1.0);
      ++cells[size_t(std::floor(u * 1024))];
    }
    EXPECT_EQ(*std::min_element(cells.begin(), cells.end()), 1) << "coordinate " << j;
    EXPECT_EQ(*std::max_element(cells.begin(), cells.end()), 1) << "coordinate " << j;
  }
  EXPECT_EQ(features::sobol_box_states(o, 3, 1024, 7), X);
  EXPECT_NE(features::sobol_box_states(o, 3, 1024, 8), X);
  EXPECT_EQ(features::sobol_box_states(o, 3, 100, 7), X.topRows(100));  // a prefix of the same sequence

  // E[u1 u2 u3] = 1/8 on the unit cube. A uniform sample of N = 4096 has a
  // standard error of sqrt((1/27 - 1/64) / N) = 0.0023; each seed's Sobol
  // estimate is inside a twentieth of it.
  features::FeaturesOptions unit;
  unit.lower = {0, 0, 0};
  unit.upper = {1, 1, 1};
  const double se = std::sqrt((1.0 / 27 - 1.0 / 64) / 4096);
  for (uint64_t seed = 1; seed <= 8; ++seed) {
    const Eigen::MatrixXd U = features::sobol_box_states(unit, 3, 4096, seed);
    const double mean = U.rowwise().prod().mean();
    EXPECT_LT(std::abs(mean - 0.125), se / 20) << "seed " << seed << ": " << mean;
  }
  EXPECT_THROW(features::sobol_box_states(unit, 2, 16, 1), std::invalid_argument);  // the box has 3 bounds
}

// polish_sampling "sobol": the polish runs on the caller's own states
// (FeaturesData::polish), reproducibly, from the same Adam phase as a
// subset polish; without them it is a logic error.
TEST(FeaturePolish, RunsOnItsOwnSobolStates) {
  const auto sde = polish_sde();
  auto data = box_data_3d(1500, 4);
  features::FeaturesOptions o = tiny_polish_options();
  o.polish_steps = 40;
  o.polish_states = 512;
  const auto subset = features::train_features(sde, o, data, quiet(3, 1));
  o.polish_sampling = features::PolishSampling::sobol;
  EXPECT_THROW(features::train_features(sde, o, data, quiet(3, 1)), std::logic_error);
  data.polish = features::sobol_box_states(o, 3, 512, 3);
  data.c_polish =
      0.5 * (data.polish.col(0) + data.polish.col(1)).array().square() + 0.5 * data.polish.col(2).array().square();
  const auto a = features::train_features(sde, o, data, quiet(3, 1));
  const auto b = features::train_features(sde, o, data, quiet(3, 1));
  EXPECT_EQ(a.polish_states, 512);
  for (size_t i = 0; i < 30; ++i) EXPECT_EQ(a.history[i], subset.history[i]) << "Adam step " << i + 1;
  EXPECT_NE(a.polish_before, subset.polish_before);  // other states
  EXPECT_LT(a.history.back()[1], 0.5 * a.polish_before) << "polish: " << a.polish_before << " -> " << a.history.back()[1];
  auto pa = a.model->parameters(), pb = b.model->parameters();
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;
}

// The value transform with a learned terminal cost: at t = T the field is
// exp(−g(ξ)) and its jet is g's, by forward mode through the decoder; the
// TorchScript export computes the same field.
TEST(DecoderTerminal, FieldJetMatchesAutogradAndTheExport) {
  auto dir = test::fresh_dir("decoder_terminal");
  const auto path = export_random_decoder(dir, {-1.0, -1.0}, {1.0, 1.0});
  const auto dec = systems::DecoderNet::load(path, 2, "cost.path");
  models::FieldOptions fo;
  fo.k = 2;
  fo.net.hidden = {8, 8};
  fo.output = models::OutputTransform::value_exp;
  fo.T = 1.0;
  fo.seed = 5;
  fo.terminal = training::decoder_terminal(dec);  // clamping box [-2, 2]^2: the range ± half its width
  models::PinnField field(fo);
  field->to(torch::kFloat64);

  torch::manual_seed(8);
  at::Tensor xi = torch::rand({30, 2}, torch::kFloat64) * 3.0 - 1.5;  // inside the clamping box
  at::Tensor t = torch::full({30, 1}, 1.0, torch::kFloat64);
  auto j = field->jet(xi, t);
  // g's derivatives by autograd through the TorchScript decode.
  auto m = torch::jit::load(path);
  at::Tensor x = xi.clone().requires_grad_(true);
  at::Tensor g = m.get_method("decode")({x}).toTensor();
  at::Tensor gx = torch::autograd::grad({g.sum()}, {x}, {}, true, true)[0];
  at::Tensor gxx = torch::zeros_like(xi);
  for (int i = 0; i < 2; ++i)
    gxx.select(1, i).copy_(torch::autograd::grad({gx.select(1, i).sum()}, {x}, {}, true)[0].select(1, i));
  EXPECT_LT((j.g - g.detach()).abs().max().item<double>(), 1e-10);
  EXPECT_LT((j.g_x - gx.detach()).abs().max().item<double>(), 1e-10);
  EXPECT_LT((j.g_xx - gxx.detach()).abs().max().item<double>(), 1e-10);
  EXPECT_LT((j.u - torch::exp(-g.detach())).abs().max().item<double>(), 1e-10);

  // Outside the clamping box r_T is constant: zero derivatives there.
  at::Tensor out = torch::tensor({{5.0, 0.3}}, torch::kFloat64);
  auto jo = field->jet(out, torch::full({1, 1}, 1.0, torch::kFloat64));
  EXPECT_EQ(jo.g_x[0][0].item<double>(), 0.0);
  EXPECT_NE(jo.g_x[0][1].item<double>(), 0.0);

  const std::string mp = (dir / "model.pt").string();
  models::export_torchscript(field, mp);
  auto mm = torch::jit::load(mp);
  at::Tensor tt = torch::rand({30, 1}, torch::kFloat64);
  at::Tensor a = mm.forward({xi, tt}).toTensor(), b = field->forward(xi, tt).detach();
  EXPECT_LT((a - b).abs().max().item<double>(), 1e-12);
}

// The samplers evaluate the decoder from a table: reduced Monte Carlo with a
// decoder cost agrees with the finite-difference solution of the same
// reduced problem (which evaluates the decoder itself) within its standard
// error.
TEST(DecoderCost, ReducedMonteCarloMatchesFiniteDifferences) {
  auto dir = test::fresh_dir("decoder_mc");
  const auto path = export_random_decoder(dir, {-1.0, -1.0}, {1.0, 1.0});
  reduction::ReducedModel model;
  model.problem = reduction::ProblemKind::value;
  model.cost = systems::FeatureCost(decoder_spec(path));
  reduction::ReducedFeature f1, f2;
  f1.alpha = reduction::Fit1D::constant_fit(0.5);
  f1.drift = reduction::Fit1D::affine_fit(-0.5, 0.0);
  f2.alpha = reduction::Fit1D::constant_fit(0.3);
  f2.drift = reduction::Fit1D::constant_fit(0.2);
  model.features = {f1, f2};
  model.exact = true;
  const double T = 1.0;
  const std::vector<std::vector<double>> region = {{-0.5, 0.0, 0.5}, {-0.5, 0.0, 0.5}};
  reference::ReferenceOptions ro;
  ro.fd_points = 201;
  const std::vector<double> times = {0.0, 0.5};
  auto fd = reference::make_exact_solution(model, T, region, times, ro);
  EXPECT_EQ(fd->method(), "fd_2d_adi");
  sampling::SimulateOptions so;
  so.paths = 20000;
  so.dt_sim = 0.005;
  std::vector<Eigen::VectorXd> starts = {Eigen::Vector2d(-0.5, 0.5), Eigen::Vector2d(0.0, 0.0),
                                         Eigen::Vector2d(0.5, -0.5)};
  auto data = sampling::simulate_reduced(model, model.problem, T, starts, times, so, quiet(7));
  int checked = 0;
  for (const auto& r : data.rows) {
    Eigen::VectorXd xi = Eigen::Map<const Eigen::VectorXd>(r.xi.data(), 2);
    const double exact = fd->value(xi, r.t);
    // 4 standard errors, plus the O(dt²) quadrature and table errors (~1e-4 relative).
    EXPECT_NEAR(r.value, exact, 4.0 * r.stderr_value + 2e-4 * exact) << "xi = " << xi.transpose() << ", t = " << r.t;
    ++checked;
  }
  EXPECT_EQ(checked, 6);
}

// At t = T a field with a zero network is exactly exp(−r_T(p(x))): with the
// field's features equal to the truth's the state errors vanish; with the
// field's features off by a factor they do not.
TEST(StateEval, ExactAtTheTerminalTimeForAZeroNetworkOnTheTruthsFeatures) {
  systems::SystemOptions so;
  so.dim = 3;
  so.drift.A.dense = (Eigen::Matrix3d() << 1, 0, 1, 0, 1, -1, 0, 0, 1).finished();
  so.sigma.scalar = 1.0;
  const auto sde = systems::Sde::from_options(so, false);
  Eigen::MatrixXd W(2, 3);
  W << 1, 1, 0, 0, 0, 1;
  systems::LinearFeatures truth(W.sparseView());
  systems::LinearFeatures twice((2.0 * W).sparseView());
  systems::CostSpec cs;
  cs.weights = Eigen::Vector2d(0.5, 0.5);
  systems::FeatureCost cost(cs);

  models::FieldOptions fo;
  fo.k = 2;
  fo.net.hidden = {8};
  fo.output = models::OutputTransform::value_exp;
  fo.T = 1.0;
  fo.terminal.kind = models::TerminalCost::Kind::quadratic;
  fo.terminal.weights = {0.5, 0.5};
  models::PinnField field(fo);
  field->to(torch::kFloat64);
  {
    torch::NoGradGuard g;
    for (auto& p : field->parameters()) p.zero_();
  }
  training::StateEvalOptions eo;
  eo.count = 500;
  eo.lower = {-1, -1, -1};
  eo.upper = {1, 1, 1};
  eo.times = {1.0, 0.5};
  eo.T = 1.0;
  eo.field_box = {{-2.0, 2.0}, {-1.0, 1.0}};
  auto s = training::evaluate_at_states(field, sde, truth, truth, cost, eo, quiet(3));
  EXPECT_EQ(s.truth_method, "riccati");
  EXPECT_TRUE(s.truth_exact);
  ASSERT_EQ(s.slices.size(), 2u);
  EXPECT_EQ(s.slices[0].points, 500);
  EXPECT_LT(s.slices[0].pct_err, 1e-9);
  EXPECT_LT(s.slices[0].v_abs_err, 1e-9);
  EXPECT_GT(s.slices[1].pct_err, 1.0);  // a zero network is not the solution at horizon 0.5
  EXPECT_EQ(s.outside_field_box, 0);
  auto off = training::evaluate_at_states(field, sde, twice, truth, cost, eo, quiet(3));
  EXPECT_GT(off.slices[0].pct_err, 10.0);
  EXPECT_GT(off.outside_field_box, 0);  // 2ξ leaves the field's grid
  // The same seed draws the same states.
  auto again = training::evaluate_at_states(field, sde, twice, truth, cost, eo, quiet(3, 1));
  EXPECT_EQ(again.slices[0].pct_err, off.slices[0].pct_err);
}

// `pirl features` with autoencoder.pipeline: both pipelines run, their run
// configs are written (and rerun by pirl run), and the comparison is in
// metrics.json and report.md; located errors for the new keys.
// `config` (an experiments/ file with autoencoder.pipeline) at a size that
// runs in seconds.
nlohmann::json small_loop(const std::string& config) {
  auto cfg = test::read_json(test::source_path(config));
  cfg["autoencoder"]["grid_step"] = 0.2;
  cfg["autoencoder"]["epochs"] = 2;
  cfg["autoencoder"]["iterations"] = 10;
  cfg["autoencoder"]["batch"] = 200;
  cfg["autoencoder"]["encoder"] = {16};
  cfg["autoencoder"]["decoder"] = {16};
  cfg["autoencoder"]["restarts"] = 1;
  cfg["autoencoder"]["refit_steps"] = 40;
  cfg["autoencoder"]["polish_steps"] = 10;
  cfg["autoencoder"]["polish_states"] = 200;
  cfg["train"]["adam_steps"] = 100;
  cfg["train"]["lbfgs_steps"] = 0;
  cfg["simulate"]["paths"] = 200;
  cfg["evaluate"]["states"]["count"] = 300;
  cfg["reference"] = {{"fd_points", 101}, {"fd_dt", 0.01}};
  cfg.erase("scales");
  return cfg;
}

TEST(FeaturesCli, PipelineComparesLearnedAndAnalyticFeaturesAtStates) {
  auto dir = test::fresh_dir("features_pipeline");
  auto path = test::write_config(dir, "loop.json", small_loop("experiments/features_loop_3d.json"));
  auto out = dir / "out";
  // A relative --out, as the suite gives: the written configs must find encoder.pt.
  auto r = test::run_pirl({"features", path, "--out", std::filesystem::relative(out, std::filesystem::current_path()).string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(out / "metrics.json");
  ASSERT_TRUE(m.contains("pipeline")) << m.dump();
  // The decoder refit lowers L_RC over the training states (the encoder is frozen).
  EXPECT_EQ(m["refit"]["steps"].get<int64_t>(), 40);
  EXPECT_LT(m["refit"]["rc_after"].get<double>(), m["refit"]["rc_before"].get<double>());
  for (const char* p : {"learned", "analytic"}) {
    const auto& x = m["pipeline"][p];
    EXPECT_TRUE(std::isfinite(x["states_pct_err"].get<double>())) << p;
    EXPECT_EQ(x["state_eval"]["states"].get<int64_t>(), 300) << p;
    EXPECT_EQ(x["state_eval"]["truth"]["method"], "riccati") << p;
    EXPECT_TRUE(std::filesystem::exists(out / ("pipeline_" + std::string(p)) / "model.pt")) << p;
  }
  EXPECT_EQ(m["pipeline"]["analytic"]["exact"], true);
  EXPECT_EQ(m["pipeline"]["analytic"]["state_eval"]["outside_field_box"].get<int64_t>(), 0);
  // The decoder's range on the learned features' box, against the training
  // costs' (c >= 0: the Fig. 6 quadratic of the features); the warning is
  // given exactly when it leaves that range by more than its width.
  const auto& box = m["pipeline"]["decoder_on_grid_box"];
  const double gmin = box["min"].get<double>(), gmax = box["max"].get<double>();
  const double cmin = box["train_cost_min"].get<double>(), cmax = box["train_cost_max"].get<double>();
  EXPECT_LE(gmin, gmax);
  EXPECT_GE(cmin, 0.0);
  EXPECT_LT(cmin, cmax);
  const bool wild = gmin < cmin - (cmax - cmin) || gmax > cmax + (cmax - cmin);
  EXPECT_EQ(box["leaves_cost_range"].get<bool>(), wild);
  EXPECT_EQ(test::read_text(out / "report.md").find("**Warning:** the decoder") != std::string::npos, wild);
  auto lc = test::read_json(out / "pipeline_learned.json");
  EXPECT_EQ(lc["features"]["type"], "torchscript");
  EXPECT_EQ(lc["features"]["path"], "encoder.pt");
  EXPECT_EQ(lc["cost"]["type"], "decoder");
  EXPECT_TRUE(lc["evaluate"].contains("truth"));
  EXPECT_NE(test::read_text(out / "report.md").find("The pipeline on learned features"), std::string::npos);
  // The written config reruns with pirl run, to the same state errors.
  auto rr = test::run_pirl({"run", (out / "pipeline_learned.json").string(), "--out", (dir / "rerun").string(), "-q"});
  ASSERT_EQ(rr.exit_code, 0) << rr.err;
  auto rm = test::read_json(dir / "rerun" / "metrics.json");
  EXPECT_EQ(rm["state_eval"]["test"]["pct_err"], m["pipeline"]["learned"]["state_eval"]["test"]["pct_err"]);

  // Python loads the learned pipeline's model (its terminal cost is the
  // decoder) and the encoder, and they compose: φ(p(x), T) = exp(−decode(p(x))).
  if (std::system("/usr/bin/python3 -c 'import torch' >/dev/null 2>&1") == 0) {
    std::ofstream(dir / "check.py") << "import sys, torch\n"
                                       "m = torch.jit.load(sys.argv[1]); e = torch.jit.load(sys.argv[2])\n"
                                       "x = torch.tensor([[0.2, -0.3, 0.5], [-0.6, 0.1, 0.0]], dtype=torch.float64)\n"
                                       "xi = e(x).double()\n"
                                       "phi = m(xi, torch.full((2, 1), float(m.T), dtype=torch.float64)).double()\n"
                                       "print('%.9e' % (phi - torch.exp(-e.decode(xi).double())).abs().max().item())\n";
    const std::string cmd = "/usr/bin/python3 " + (dir / "check.py").string() + " " +
                            (out / "pipeline_learned" / "model.pt").string() + " " + (out / "encoder.pt").string() +
                            " > " + (dir / "py.txt").string() + " 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << test::read_text(dir / "py.txt");
    std::ifstream in(dir / "py.txt");
    double diff = 1.0;
    ASSERT_TRUE(in >> diff) << test::read_text(dir / "py.txt");
    EXPECT_LT(diff, 1e-5);  // float32 model and encoder
  }

  // Located input errors: exit 2, nothing written.
  auto bad = lc;
  bad["evaluate"].erase("states");
  auto bp = test::write_config(out, "bad_truth.json", bad);  // beside encoder.pt
  auto rb = test::run_pirl_in_process({"run", bp, "--out", (dir / "bad").string(), "-q"});
  EXPECT_EQ(rb.exit_code, 2);
  EXPECT_NE(rb.err.find("evaluate.truth"), std::string::npos) << rb.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "bad" / "metrics.json"));
  auto nodec = lc;
  nodec["cost"]["path"] = (dir / "loop.json").string();  // not TorchScript
  auto np = test::write_config(out, "bad_decoder.json", nodec);
  auto rn = test::run_pirl_in_process({"run", np, "--out", (dir / "bad2").string(), "-q"});
  EXPECT_EQ(rn.exit_code, 2);
  EXPECT_NE(rn.err.find("cost.path"), std::string::npos) << rn.err;
}

// Control on learned features (control_loop_3d.json): the loop runs `pirl
// control` on both pipelines with their value models; the learned one's
// gradient flows through the encoder, and both closed loops pay the
// analytic cost against the same exact LQ controller with the same noise.
TEST(FeaturesCli, ControlOnLearnedFeaturesPaysTheTruthsCostBesideTheAnalyticOne) {
  auto dir = test::fresh_dir("control_loop");
  auto cfg = small_loop("experiments/control_loop_3d.json");
  cfg["control"]["rollouts"] = 64;
  cfg["control"]["dt"] = 0.02;
  cfg["control"]["refine"] = {{"naive_rollouts", {64, 256}}, {"is_rollouts", {64}}, {"replications", 2}};
  auto path = test::write_config(dir, "loop.json", cfg);
  auto out = dir / "out";
  auto r = test::run_pirl({"features", path, "--out", out.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(out / "metrics.json");
  const auto& learned = m["pipeline"]["learned"]["control"];
  const auto& analytic = m["pipeline"]["analytic"]["control"];
  ASSERT_TRUE(learned.is_object() && analytic.is_object()) << m["pipeline"].dump(2);
  EXPECT_EQ(learned["costs"], "evaluate.truth");
  EXPECT_EQ(analytic["costs"], "config");
  for (const auto* c : {&learned, &analytic}) {
    EXPECT_TRUE(std::isfinite((*c)["pinn_gap_pct"].get<double>())) << c->dump(2);
    EXPECT_EQ((*c)["cost"]["pinn"]["rollouts"].get<int64_t>(), 64 * int64_t(cfg["control"]["initial_features"].size()));
  }
  // The same truth, states and noise: the exact and zero controllers pay the same.
  for (const char* who : {"optimal", "zero"})
    EXPECT_NEAR(learned["cost"][who]["mean"].get<double>(), analytic["cost"][who]["mean"].get<double>(),
                1e-9 * std::abs(analytic["cost"][who]["mean"].get<double>()))
        << who;
  EXPECT_NE(learned["cost"]["pinn"]["mean"], analytic["cost"]["pinn"]["mean"]);
  // The refinement ran on the learned features, against the exact controller.
  auto lm = test::read_json(out / "pipeline_learned" / "control" / "metrics.json");
  ASSERT_TRUE(lm["refine"].contains("states")) << lm["refine"].dump(2);
  EXPECT_TRUE(std::isfinite(lm["refine"]["states"][0]["pinn_v_err"].get<double>()));
  EXPECT_NE(test::read_text(out / "report.md").find("### Control on the learned features"), std::string::npos);
  // The written config runs alone with `pirl control`, to the same costs.
  auto lc = test::read_json(out / "pipeline_learned.json");
  EXPECT_FALSE(lc["control"].contains("initial_features"));  // lifted by the analytic features
  EXPECT_EQ(lc["control"]["initial_states"].size(), cfg["control"]["initial_features"].size());
  auto rc = test::run_pirl({"control", (out / "pipeline_learned.json").string(), "--model",
                            (out / "pipeline_learned" / "model.pt").string(), "--out", (dir / "again").string(), "-q"});
  ASSERT_EQ(rc.exit_code, 0) << rc.err;
  auto again = test::read_json(dir / "again" / "metrics.json");
  EXPECT_EQ(again["cost"]["pinn"]["mean"], learned["cost"]["pinn"]["mean"]);
  EXPECT_EQ(again["costs"], "evaluate.truth");
}

}  // namespace
}  // namespace pirl
