#include "io/resources.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "models/jet_support.hpp"

namespace pirl::io {

namespace {

// Throughputs on one core of the project's machines (docs/performance.md):
// the full-dimensional sampler draws ~1.4e8 normals/s per core; the reduced
// sampler's per-lane work per step is of the same order per feature.
constexpr double kNormalsPerS = 1.4e8;
// One PINN training step costs ~4e-10 s per unit of N × Σ(in·out) × (2 + 2k)
// with autograd derivatives (5.5 ms for 1100 points, 3 × 32 tanh, k = 2);
// the fused jet is ~3.5x faster.
constexpr double kTrainUnitS = 4e-10;
constexpr double kJetSpeedup = 3.5;
// A finite-difference node update (tridiagonal / ADI sweeps).
constexpr double kFdNodeS = 2e-8;

}  // namespace

const double kMaxSeconds = 30.0 * 86400.0;

namespace {

std::string num(double v) {
  char b[32];
  if (v >= 1e6)
    std::snprintf(b, sizeof b, "%.3g", v);
  else
    std::snprintf(b, sizeof b, "%.0f", v);
  return b;
}

double grid_points(const ExperimentConfig& cfg) {
  double g = 1.0;
  for (const auto& ax : cfg.grid.xi) g *= double(ax.size());
  return g;
}

double level_count(const ExperimentConfig& cfg) {
  if (cfg.reduction.fit == reduction::ReductionOptions::Fit::chebyshev)
    return double(cfg.reduction.chebyshev_points) * double(cfg.grid.xi.size());
  double l = 0.0;
  for (const auto& ax : cfg.grid.xi) l += double(ax.size());
  return l;
}

// Euler steps of the longest horizon.
double euler_steps(const ExperimentConfig& cfg) {
  const bool value = cfg.problem.kind == reduction::ProblemKind::value;
  double h = 0.0;
  for (double t : cfg.grid.t) h = std::max(h, value ? cfg.problem.T - t : t);
  return std::max(1.0, std::round(h / cfg.simulate.dt_sim));
}

double nnz_A(const ExperimentConfig& cfg) {
  const auto& d = cfg.system.drift;
  const double n = cfg.system.dim;
  if (d.kind != systems::DriftSpec::Kind::linear) return n;
  switch (d.A.form) {
    case systems::MatrixSpec::Form::dense: return double((d.A.dense.array() != 0.0).count());
    case systems::MatrixSpec::Form::sparse: return double(d.A.triplets.size());
    case systems::MatrixSpec::Form::banded_blocks: return n * double(d.A.bands.size() + 1);
  }
  return n;
}

int noise_dim(const ExperimentConfig& cfg) {
  return cfg.system.sigma.kind == systems::DiffusionSpec::Kind::dense ? int(cfg.system.sigma.dense.cols())
                                                                       : cfg.system.dim;
}

bool linear_features(const ExperimentConfig& cfg) {
  return cfg.features.kind == systems::FeatureSpec::Kind::linear ||
         cfg.features.kind == systems::FeatureSpec::Kind::sum;
}

void add_system(const ExperimentConfig& cfg, std::vector<ResourceItem>& items) {
  const double n = cfg.system.dim;
  const auto& d = cfg.system.drift;
  if (d.kind == systems::DriftSpec::Kind::linear && d.A.form == systems::MatrixSpec::Form::dense)
    // The parsed JSON (~16 B per number) plus the Eigen copy.
    items.push_back({"dense drift matrix", num(n) + " x " + num(n), n * n * 24.0, n * n * 2e-9, false,
                     {"system.drift.A (a \"sparse\" or \"banded\" form stores only the nonzeros)", "system.dim"}});
  if (cfg.system.sigma.kind == systems::DiffusionSpec::Kind::dense) {
    const double m = double(cfg.system.sigma.dense.cols());
    items.push_back({"dense sigma", num(n) + " x " + num(m), n * m * 24.0, 0.0, false, {"system.sigma", "system.dim"}});
  }
  if (cfg.system.nominal.K.size() > 0)
    // σK is formed densely (n × n) for the closed loop.
    items.push_back({"nominal closed loop sigma K", num(n) + " x " + num(n), n * n * 8.0 * 2, n * n * double(noise_dim(cfg)) * 1e-9,
                     false, {"system.nominal.K", "system.dim"}});
}

void add_reduction(const ExperimentConfig& cfg, std::vector<ResourceItem>& items) {
  const double n = cfg.system.dim, S = cfg.reduction.samples_per_level, L = level_count(cfg);
  const double m = noise_dim(cfg);
  const bool closed = linear_features(cfg) && cfg.reduction.method != reduction::ReductionOptions::Method::autograd;
  ResourceItem it;
  it.what = "reduction level-set samples";
  it.keys = {"reduction.samples_per_level", "system.dim"};
  if (closed) {
    it.detail = num(S) + " states x n = " + num(n) + " per level, " + num(L) + " levels";
    it.bytes = S * n * 8.0 * 2;
    it.seconds = L * S * (n + nnz_A(cfg)) * 4e-9;
  } else {
    // Autograd keeps the graph of the projection and the Hessian-vector
    // products, and σ as a dense n × m matrix.
    it.what = "reduction level-set samples (autograd)";
    const auto sk = cfg.system.sigma.kind;
    const bool diagonal = sk == systems::DiffusionSpec::Kind::scalar || sk == systems::DiffusionSpec::Kind::diagonal ||
                          (sk == systems::DiffusionSpec::Kind::module && cfg.system.sigma.diagonal_form);
    if (diagonal && n > 64) {
      // σ stays a vector, and a diagonal ∇²p takes 2 Hessian-vector products
      // per state (reduction/coefficients.hpp); a non-diagonal one takes m.
      it.detail = num(S) + " states x n = " + num(n) + ", diagonal sigma (m = " + num(m) +
                  " Hessian-vector products per state if the feature's Hessian is not diagonal)";
      it.bytes = S * n * 8.0 * 24;
      it.seconds = L * S * n * (2 + cfg.reduction.projection_iters) * 5e-9;
    } else {
      it.detail = num(S) + " states x n = " + num(n) + " x m = " + num(m);
      it.bytes = S * n * 8.0 * 24 + n * m * 8.0;
      it.seconds = L * S * n * (m + cfg.reduction.projection_iters) * 5e-9;
    }
    it.keys.push_back("reduction.method");
  }
  items.push_back(it);
}

void add_dataset(const ExperimentConfig& cfg, double rows, const std::string& why, std::vector<ResourceItem>& items,
                 std::vector<std::string> keys) {
  const double k = cfg.k();
  // Rows in memory (a vector per row) plus the CSV text written from them.
  items.push_back({"dataset rows" + why, num(rows) + " rows of k = " + num(k) + " features",
                   rows * ((k + 10) * 8.0 + 24.0 * (k + 5)), rows * 5e-7, false, std::move(keys)});
}

void add_sampling(const ExperimentConfig& cfg, sampling::SimulateOptions::Mode mode, double paths,
                  const ResourceOptions& opt, std::vector<ResourceItem>& items) {
  const double G = cfg.simulate.states.empty() || mode == sampling::SimulateOptions::Mode::reduced
                       ? grid_points(cfg)
                       : double(cfg.simulate.states.size());
  const double H = double(cfg.grid.t.size()), steps = euler_steps(cfg), n = cfg.system.dim, k = cfg.k();
  const double blocks = std::ceil(paths / double(cfg.simulate.block));
  const double tasks = G * std::min(blocks, 16.0);
  ResourceItem mc;
  mc.parallel = true;
  mc.keys = {"simulate.paths", "simulate.dt_sim", "grid.xi"};
  if (mode == sampling::SimulateOptions::Mode::reduced) {
    mc.what = "Monte Carlo (reduced)";
    mc.detail = num(G) + " start points x " + num(paths) + " paths x " + num(steps) + " steps x k = " + num(k);
    mc.bytes = tasks * H * 32.0 + double(opt.threads) * k * 16 * 8 * 20;
    mc.seconds = G * paths * steps * k * 1.5 / kNormalsPerS;
  } else {
    mc.what = "Monte Carlo (full-dimensional)";
    mc.detail = num(G) + " start points x " + num(paths) + " paths x " + num(steps) + " steps x n = " + num(n);
    // Lifted start states, the block moments, and two n x 16 path states per thread.
    mc.bytes = G * n * 8.0 + tasks * H * 32.0 + double(opt.threads) * (2 * n + k + 64) * 16 * 8.0;
    mc.seconds = G * paths * steps * (n + 0.25 * nnz_A(cfg)) / kNormalsPerS;
    mc.keys.push_back("system.dim");
  }
  items.push_back(mc);
}

void add_reference(const ExperimentConfig& cfg, std::vector<ResourceItem>& items) {
  const bool value = cfg.problem.kind == reduction::ProblemKind::value;
  const bool quadratic = cfg.cost.kind == systems::CostSpec::Kind::quadratic;
  const auto& ro = cfg.reference;
  // "auto" picks Riccati for linear-quadratic value problems (cheap); the
  // rest is finite differences.
  using reference::ReferenceMethod;
  const bool riccati =
      ro.method == ReferenceMethod::riccati || (ro.method == ReferenceMethod::automatic && value && quadratic);
  if (riccati) return;
  bool coupled = !ro.fd_split || (value && !quadratic);
  if (!value)
    for (int j = 0; j < cfg.cost.C.rows(); ++j) coupled |= (cfg.cost.C.row(j).array() != 0.0).count() > 1;
  const double N = ro.fd_points, T = cfg.problem.T, steps = std::ceil(T / ro.fd_dt) + ro.fd_rannacher_steps;
  const double snaps = double(cfg.grid.t.size() + cfg.evaluate.test_t.size() + 2);
  ResourceItem it;
  it.keys = {"reference.fd_points", "reference.fd_dt"};
  if (coupled && cfg.k() == 2) {
    it.what = "finite-difference reference (2-D)";
    it.detail = num(N) + " x " + num(N) + " nodes, " + num(snaps) + " snapshots, " + num(steps) + " steps";
    it.bytes = N * N * 8.0 * (16 + snaps);
    it.seconds = steps * N * N * kFdNodeS * 2;
    it.keys.push_back("reference.fd_split");
  } else {
    it.what = "finite-difference reference (1-D per feature)";
    it.detail = num(cfg.k()) + " x " + num(N) + " nodes, " + num(steps) + " steps";
    it.bytes = double(cfg.k()) * N * 8.0 * (12 + snaps);
    it.seconds = double(cfg.k()) * steps * N * kFdNodeS;
  }
  items.push_back(it);
}

void add_training(const ExperimentConfig& cfg, double data_rows, std::vector<ResourceItem>& items) {
  const auto& o = cfg.train;
  const double k = cfg.k();
  const double N = double(o.collocation) + (o.anchors ? data_rows : 0.0);
  double macs = 0.0, width = 0.0, in = k + 1;
  for (int64_t h : o.hidden) {
    macs += in * double(h);
    width += double(h);
    in = double(h);
  }
  macs += in;
  const double q = 2 + 2 * k;  // u, u_t, u_x (k), u_xx (k)
  const double bytes_per = o.dtype == FloatType::float64 ? 8.0 : 4.0;
  ResourceItem it;
  it.what = "PINN training tensors";
  it.detail = num(N) + " points (collocation + anchors) x " + num(width) + " hidden units x " + num(q) +
              " derivative components";
  // Forward values of every layer for every derivative component, kept for
  // the backward pass (and for the second derivatives), ~10 copies.
  it.bytes = N * width * q * bytes_per * 10 + data_rows * (k + 4) * 8.0 * 3;
  const double per_step = N * macs * q * kTrainUnitS / (o.derivatives == models::Derivatives::autograd ? 1.0 : kJetSpeedup);
  it.seconds = per_step * (double(o.adam_steps) + 1.5 * double(o.lbfgs_steps));
  it.keys = {"train.collocation", "train.hidden", "train.adam_steps", "train.lbfgs_steps"};
  if (o.anchors && data_rows > o.collocation) it.keys.push_back("train.anchors");
  items.push_back(it);
  // Evaluation on the grid (every grid time and test slice).
  const double G = grid_points(cfg), times = double(cfg.grid.t.size() + cfg.evaluate.test_t.size());
  items.push_back({"evaluation on the grid", num(G) + " points x " + num(times) + " times",
                   G * (k + 2) * 8.0 * 4 + G * 8.0 * 3, G * times * macs * 2e-9, false, {"grid.xi"}});
}

// pirl control: the closed loop (every initial state x rollouts x Euler
// steps of the full n-dimensional SDE, per controller) and the
// importance-sampling refinement (replications x the largest naive and IS
// rollout counts per refined state, each to the horizon).
void add_control(const ExperimentConfig& cfg, std::vector<ResourceItem>& items) {
  const auto& co = cfg.control;
  const double n = cfg.system.dim, S = double(co.initial_states.size() + co.initial_features.size());
  const double span = co.horizon > 0 ? co.horizon : cfg.problem.T;
  const double steps = std::max(1.0, std::round(span / co.dt));
  const double C = double(co.controllers.size());
  // Per step and rollout: a normal per noise dimension, the drift, and the
  // controller (the feature map and the value model's gradient, ~ n).
  const double per_step = noise_dim(cfg) + 0.25 * nnz_A(cfg) + n;
  ResourceItem loop;
  loop.what = "closed loop";
  loop.detail = num(S) + " initial states x " + num(double(co.rollouts)) + " rollouts x " + num(steps) +
                " steps x n = " + num(n) + " x " + num(C) + " controllers";
  loop.bytes = S * n * 8.0 + S * double(co.rollouts) * C * 8.0 * 2 + double(co.block) * n * 8.0 * 4 * 16;
  loop.seconds = S * double(co.rollouts) * steps * per_step * C / kNormalsPerS;
  loop.parallel = true;
  loop.keys = {"control.rollouts", "control.dt", "control.horizon", "control.initial_states"};
  items.push_back(loop);
  if (!co.refine.enabled) return;
  double naive = 0, is = 0;
  for (int64_t v : co.refine.naive_rollouts) naive = std::max(naive, double(v));
  for (int64_t v : co.refine.is_rollouts) is = std::max(is, double(v));
  const double R = double(co.refine.replications), Sr = double(co.refine.states.size());
  ResourceItem ref;
  ref.what = "importance-sampling refinement";
  ref.detail = num(Sr) + " states x " + num(R) + " replications x (" + num(naive) + " naive + " + num(is) +
               " IS rollouts) x " + num(steps) + " steps x n = " + num(n);
  ref.bytes = Sr * R * (naive + is) * 8.0 * 2 + double(co.refine.block) * n * 8.0 * 4 * 16;
  ref.seconds = Sr * R * (naive * (noise_dim(cfg) + 0.25 * nnz_A(cfg)) + is * per_step) * steps / kNormalsPerS;
  ref.parallel = true;
  ref.keys = {"control.refine.naive_rollouts", "control.refine.is_rollouts", "control.refine.replications"};
  items.push_back(ref);
}

// pirl features: the training states (grid or samples), the autoencoder's
// Adam steps and L-BFGS polish, and the decoder refit.
//
// Time per state and pass of the encoder (~n + 6 passes for the
// comparison-theorem loss's Hessian-vector products, twice that for the
// tangential one) is a · units + b · macs: elementwise work per unit plus
// GEMM work per multiply-add, which runs far faster per MAC in wide layers.
// Fitted to the 3-d architecture study's nine encoders, features_3d's
// [100, 10] and features_20d's [16] (2026-12-15, one thread of the 2-core
// AMD EPYC; within 0.8-1.2x of each phase's measured time, except
// features_20d's tangential Adam phase, under by 1.5x). The earlier single
// per-MAC constant overstated the five-layer encoders' time 5-14x.
constexpr double kFeatStepS = 6e-3;            // per Adam step: batch grouping, optimizer
constexpr double kFeatPreimageUnitS = 7.5e-9;  // preimage (or no) L_CT, per unit, state and pass
constexpr double kFeatPreimageMacS = 1.4e-10;  // ... per multiply-add
// The tangential L_CT (double backward), per L-BFGS iteration or Adam step;
// the polish's line-search evaluations are included.
constexpr double kFeatTangentUnitS = 2.2e-8;
constexpr double kFeatTangentMacS = 4.2e-10;
// The tangential L_CT by the encoder's fused third-order jet (the default
// where it applies, features/learn.cpp): per state and L-BFGS iteration (or
// Adam step) in float32, a fixed a · k n² (the loss's tensor ops on the k
// n×n Hessians), plus b per unit and stream (the activation's elementwise
// jet), plus c per multiply-add and stream (S = 1 + 2n + n(n+1)/2 streams).
// Fitted to the polish on 5,000 states of features_3d of the 3-d study's
// seven float32-timed encoders (2026-12-20, one thread of a 2-core AMD EPYC
// VM with AVX-512, after the jets began to reuse their workspace: [16] 0.011
// s per iteration, [64] 0.019, [128] 0.034, [16, 64, 16] 0.034, [64, 64, 64]
// 0.052, [64, 128, 128, 128, 64] 0.18, and [16, 64, 128, 64, 16] 0.19 in
// float64, counted as half that); the estimate is within 0.86-1.10x of each.
// The earlier two-term fit (2026-12-17) overstated them 1.2-3.9x: its
// timings included the page faults of a fresh workspace per evaluation.
constexpr double kFeatJet3FixedS = 8.2e-8;
constexpr double kFeatJet3UnitS = 2.9e-9;
constexpr double kFeatJet3MacS = 2.4e-11;
// Decoder refit: encoding every training state (in chunks: ~1 s for the 3-d
// study's 824,241 states), then per iteration and refit state a · units +
// b · MACs of the decoder, in float64 (features/learn.cpp). Fitted to
// features_3d's [10, 100] (1000 iterations on 20,000 states: 33.9 s) and
// features_20d's [64, 64] (500: 23.6 s).
constexpr double kFeatEncodeStateS = 1.2e-6;
constexpr double kFeatRefitUnitS = 1.34e-8;
constexpr double kFeatRefitMacS = 1.5e-10;
// The varpro refit also forms its output layer's normal equations, (m + 1)^2
// MACs per state and evaluation (one gemm, m the last hidden width): the
// study's [16, 64, 128, 64, 16] refit (2,440 iterations of 3 starts on
// 20,000 states, 108 s, 2026-12-20, beside a build) gives 5.4e-11 s per MAC
// beyond the L-BFGS refit's cost. The estimate counts every iteration asked;
// projected fits usually converge far earlier (60-260 iterations for the
// study's other rows).
constexpr double kFeatProjectMacS = 5.4e-11;

void add_features(const ExperimentConfig& cfg, std::vector<ResourceItem>& items) {
  const auto& o = cfg.autoencoder;
  const double n = cfg.system.dim;
  const double states = o.grid_step > 0 ? features::grid_state_count(o) : double(o.samples);
  items.push_back({"feature-learning states", num(states) + " states x n = " + num(n),
                   states * (2 * n + 4) * 8.0, states * n * 2e-8, false,
                   {"autoencoder.grid_step", "autoencoder.samples", "autoencoder.lower", "autoencoder.upper"}});
  // An MLP's multiply-adds and units (hidden and output) from `in` inputs to `out` outputs.
  struct MlpSize {
    double macs = 0.0, units = 0.0;
  };
  auto mlp_size = [](double in, const std::vector<int64_t>& hidden, double out) {
    MlpSize m;
    for (int64_t h : hidden) {
      m.macs += in * double(h);
      in = double(h);
      m.units += double(h);
    }
    m.macs += in * out;
    m.units += out;
    return m;
  };
  const MlpSize enc = mlp_size(n, o.encoder, double(o.k));
  const double macs = enc.macs, units = enc.units;
  const MlpSize dec = mlp_size(double(o.k), o.decoder, 1.0);  // the refit and the polish's decoder fits
  // Memory: per state and pass, ~16 retained elements per encoder unit
  // (pre-activations, activations and their tangents for the backward).
  // Measured: the [64, 64, 128, 64, 64] polish on 5,000 states (18 passes)
  // peaked 2.35 GB above the process's start; this gives 2.2 GB. (The
  // earlier per-state proxy macs/n overstated it 21x for that encoder.)
  const double per_unit = 16.0 * (o.dtype == FloatType::float64 ? 8.0 : 4.0);
  using features::FeatureLoss;
  auto passes_of = [&](FeatureLoss loss) {
    return loss == FeatureLoss::none ? 3.0 : loss == FeatureLoss::tangential ? 2.0 * (n + 6) : n + 6;
  };
  // The tangential loss on the third-order jet: its cost per state and
  // evaluation, and its workspace per state (every hidden layer's jets and
  // the activation's values, kept for the backward, and the outputs).
  const bool jet3 = o.derivatives != models::Derivatives::autograd && models::jet3_supports(o.activation, int64_t(n));
  const double S3 = 1.0 + 2.0 * n + n * (n + 1.0) / 2.0;
  const double jet3_state_s =
      kFeatJet3FixedS * double(o.k) * n * n + kFeatJet3UnitS * S3 * units + kFeatJet3MacS * S3 * macs;
  const double jet3_state_bytes = ((units - double(o.k)) * (2.0 * S3 + 2.0) + 2.0 * double(o.k) * S3) * per_unit / 16.0;
  auto state_pass_s = [&](FeatureLoss loss) {
    return loss == FeatureLoss::tangential ? kFeatTangentUnitS * units + kFeatTangentMacS * macs
                                : kFeatPreimageUnitS * units + kFeatPreimageMacS * macs;
  };
  // The training split; an epoch is at most one pass over it (features/learn.cpp).
  const double train_states = std::max(1.0, std::floor(states * (1.0 - o.held_out)));
  const double B = std::min(double(o.batch), train_states);
  const double per_epoch = std::min(double(o.iterations), std::max(1.0, std::floor(train_states / B)));
  const double steps = double(o.restarts * o.epochs) * per_epoch;
  const double passes = passes_of(o.loss);
  ResourceItem it;
  it.what = "autoencoder training";
  it.detail = num(double(o.restarts)) + " x " + num(double(o.epochs) * per_epoch) + " steps x batch " + num(B) +
              " x " + num(passes) + " passes";
  it.bytes = B * units * passes * per_unit;
  it.seconds = steps * (kFeatStepS + B * passes * state_pass_s(o.loss));
  if (o.loss == FeatureLoss::tangential && jet3) {
    it.detail = num(double(o.restarts)) + " x " + num(double(o.epochs) * per_epoch) + " steps x batch " + num(B) +
                " on the third-order jet";
    it.bytes = B * jet3_state_bytes;
    it.seconds = steps * (kFeatStepS + B * jet3_state_s);
  }
  it.keys = {"autoencoder.epochs", "autoencoder.iterations", "autoencoder.batch", "autoencoder.encoder",
             "autoencoder.restarts"};
  items.push_back(it);
  if (o.polish_steps > 0) {
    // Full-batch L-BFGS on the tangential loss (unless the loss is "none").
    // A subset of the training states, or (polish_sampling "sobol") its own.
    const double M =
        o.polish_sampling == features::PolishSampling::sobol ? double(o.polish_states) : std::min(train_states, double(o.polish_states));
    const FeatureLoss kind = o.loss == FeatureLoss::none ? FeatureLoss::none : FeatureLoss::tangential;  // the polish's L_CT
    const double tpasses = passes_of(kind);
    ResourceItem pol;
    pol.what = "autoencoder polish";
    pol.detail = num(double(o.restarts)) + " x " + num(double(o.polish_steps)) + " L-BFGS iterations x " + num(M) +
                 " states x " + num(tpasses) + " passes";
    pol.bytes = M * units * tpasses * per_unit;
    pol.seconds = double(o.restarts * o.polish_steps) * M * tpasses * state_pass_s(kind);
    if (kind == FeatureLoss::tangential && jet3) {
      pol.detail = num(double(o.restarts)) + " x " + num(double(o.polish_steps)) + " L-BFGS iterations x " + num(M) +
                   " states on the third-order jet";
      pol.bytes = M * jet3_state_bytes;
      pol.seconds = double(o.restarts * o.polish_steps) * M * jet3_state_s;
    }
    // Widened (or narrowed) for the polish: twice the bytes and, roughly, the time.
    const FloatType pdtype = features::polish_dtype(o);
    const double wider = pdtype == o.dtype ? 1.0 : pdtype == FloatType::float64 ? 2.0 : 0.5;
    pol.bytes *= wider;
    pol.seconds *= wider;
    pol.keys = {"autoencoder.polish_steps", "autoencoder.polish_states", "autoencoder.encoder", "autoencoder.restarts"};
    items.push_back(pol);
    if (o.polish_decoder_every > 0 && o.polish_decoder_steps > 0) {
      // The decoder fits inside the polish (features/learn.cpp): one at the
      // first chunk end at or past each multiple of polish_decoder_every,
      // each polish_decoder_starts L-BFGS runs of up to polish_decoder_steps
      // iterations on the polish states, after encoding them once. It is
      // the refit's multi-start fit, so it costs what the refit costs per
      // iteration and state (in the polish's dtype; the constants are
      // float64's). An L-BFGS chunk is 20 iterations, so there is at most
      // one fit per 20.
      const double fits = std::min(std::floor(double(o.polish_steps) / double(o.polish_decoder_every)),
                                   std::ceil(double(o.polish_steps) / 20.0));
      if (fits > 0) {
        const double f64 = pdtype == FloatType::float64 ? 1.0 : 0.5;  // the refit constants are float64's
        ResourceItem fit;
        fit.what = "decoder fits in the polish";
        fit.detail = num(double(o.restarts)) + " x " + num(fits) + " fits x " +
                     (o.polish_decoder_starts > 1 ? num(double(o.polish_decoder_starts)) + " starts x " : std::string()) +
                     num(double(o.polish_decoder_steps)) + " L-BFGS iterations x " + num(M) + " states";
        // The encoded states and their costs, and the decoder's graph, as the refit's.
        fit.bytes = M * (dec.units * per_unit + (double(o.k) + 1.0) * per_unit / 16.0) * wider;
        fit.seconds = double(o.restarts) * fits *
                      (M * kFeatEncodeStateS + f64 * double(o.polish_decoder_starts * o.polish_decoder_steps) * M *
                                                   (kFeatRefitUnitS * dec.units + kFeatRefitMacS * dec.macs));
        fit.keys = {"autoencoder.polish_decoder_every", "autoencoder.polish_decoder_steps",
                    "autoencoder.polish_decoder_starts", "autoencoder.decoder"};
        items.push_back(fit);
      }
    }
  }
  if (o.refit_steps > 0) {
    // Once, for the kept restart (features/learn.cpp refits after the ranking).
    const bool lbfgs = o.refit_by_lbfgs();
    const double R = lbfgs ? std::min(train_states, double(o.refit_states)) : B;
    const double starts = lbfgs ? double(o.refit_starts) : 1.0;  // every start runs up to refit_steps
    const double m = o.decoder.empty() ? double(o.k) : double(o.decoder.back());
    const double project_macs = o.refit_optimizer == features::RefitOptimizer::varpro ? (m + 1.0) * (m + 1.0) : 0.0;
    ResourceItem ref;
    ref.what = "decoder refit";
    ref.detail = (starts > 1 ? num(starts) + " starts x " : std::string()) + num(double(o.refit_steps)) + " " +
                 enum_name(o.refit_optimizer) + " steps x " + num(R) + " states";
    // The encoded training states and their costs, and the decoder's graph on R states.
    ref.bytes = train_states * (double(o.k) + 1.0) * per_unit / 16.0 + R * dec.units * per_unit;
    ref.seconds = train_states * kFeatEncodeStateS +
                  starts * double(o.refit_steps) * R *
                      (kFeatRefitUnitS * dec.units + kFeatRefitMacS * dec.macs + kFeatProjectMacS * project_macs);
    ref.keys = {"autoencoder.refit_steps", "autoencoder.refit_states", "autoencoder.decoder",
                "autoencoder.refit_starts", "autoencoder.refit_optimizer"};
    items.push_back(ref);
  }
}

}  // namespace

double ResourceEstimate::bytes() const {
  double b = 0.0;
  for (const auto& i : items) b += i.bytes;
  return b;
}

double ResourceEstimate::seconds() const {
  double s = 0.0;
  for (const auto& i : items) s += i.parallel ? i.seconds / double(std::max(1, threads)) : i.seconds;
  return s;
}

ResourceEstimate estimate_resources(const ExperimentConfig& cfg, const ResourceOptions& opt) {
  ResourceEstimate e;
  e.threads = opt.threads;
  auto& items = e.items;
  const std::string& c = opt.command;
  const double G = grid_points(cfg), H = double(cfg.grid.t.size());
  add_system(cfg, items);
  add_reduction(cfg, items);
  if (c == "reference" || c == "train" || c == "run") {
    add_reference(cfg, items);
    if (c == "reference" || c == "run")
      add_dataset(cfg, G * H, " (reference.csv)", items, {"grid.xi", "grid.t"});
  }
  if (c == "simulate" || c == "run") {
    if (c == "simulate" && opt.sample_complexity) {
      const auto& sc = cfg.simulate.sample_complexity;
      double most = 0;
      for (int64_t p : sc.paths) most = std::max(most, double(p));
      for (const auto& m : sc.modes)
        for (int64_t p : sc.paths)
          add_sampling(cfg, m, double(p), opt, items);
      for (auto& it : items)
        if (it.what.rfind("Monte Carlo", 0) == 0) it.keys = {"simulate.sample_complexity.paths", "simulate.dt_sim", "grid.xi"};
      (void)most;
    } else {
      add_sampling(cfg, cfg.simulate.mode, double(cfg.simulate.paths), opt, items);
      const double rows = cfg.simulate.mode == sampling::SimulateOptions::Mode::full && !cfg.simulate.states.empty()
                              ? double(cfg.simulate.states.size()) * H
                              : G * H;
      add_dataset(cfg, rows, "", items, {"grid.xi", "grid.t"});
    }
  }
  if (c == "features") add_features(cfg, items);
  if (c == "control") {
    if (cfg.control.model_file.empty()) {
      add_sampling(cfg, sampling::SimulateOptions::Mode::reduced, double(cfg.simulate.paths), opt, items);
      add_training(cfg, G * H, items);
    }
    add_control(cfg, items);
  }
  if (c == "train" || c == "run" || c == "bench") {
    double rows = G * H;
    if (c == "train" && opt.train_data == "mc") {
      add_sampling(cfg, sampling::SimulateOptions::Mode::reduced, double(cfg.simulate.paths), opt, items);
    } else if (c == "train" && opt.train_data != "exact" && opt.data_rows >= 0) {
      rows = double(opt.data_rows);
    }
    if (c == "train") add_dataset(cfg, rows, " (training data)", items, {"grid.xi", "grid.t"});
    add_training(cfg, rows, items);
  }
  return e;
}

double parse_mem_available(const std::string& meminfo) {
  std::istringstream in(meminfo);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("MemAvailable:", 0) != 0) continue;
    std::istringstream f(line.substr(13));
    double v = -1;
    std::string unit;
    if (!(f >> v) || v < 0) return -1;
    f >> unit;
    if (unit == "kB" || unit == "KB") return v * 1024.0;
    if (unit == "MB") return v * 1024.0 * 1024.0;
    if (unit.empty() || unit == "B") return v;
    return -1;
  }
  return -1;
}

double available_memory_bytes() {
  std::ifstream in("/proc/meminfo");
  if (!in) return -1;
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_mem_available(ss.str());
}

std::string format_bytes(double b) {
  const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
  int u = 0;
  while (b >= 1024.0 && u < 6) {
    b /= 1024.0;
    ++u;
  }
  char buf[32];
  if (b >= 1e4)  // beyond EiB
    std::snprintf(buf, sizeof buf, "%.3g %s", b, units[u]);
  else
    std::snprintf(buf, sizeof buf, u == 0 ? "%.0f %s" : "%.1f %s", b, units[u]);
  return buf;
}

std::string describe(const ResourceEstimate& e) {
  std::string s = "about " + format_bytes(e.bytes()) + " of memory and " + format_duration(e.seconds());
  if (e.threads > 1) s += " (" + std::to_string(e.threads) + " threads)";
  // The largest time item, which is what to change when it is too long.
  const ResourceItem* slow = nullptr;
  for (const auto& i : e.items)
    if (!slow || i.seconds > slow->seconds) slow = &i;
  if (slow && slow->seconds > 0) {
    s += "; most of the time: " + slow->what + " (" + slow->detail + ")";
  }
  return s;
}

void check_resources(const ResourceEstimate& e, double available, bool force) {
  if (force) return;
  const double need = e.bytes();
  if (available >= 0 && need > available) {
    std::vector<const ResourceItem*> by_size;
    for (const auto& i : e.items) by_size.push_back(&i);
    std::sort(by_size.begin(), by_size.end(), [](auto* a, auto* b) { return a->bytes > b->bytes; });
    std::ostringstream s;
    s << "this run needs about " << format_bytes(need) << " of memory, more than the " << format_bytes(available)
      << " this machine has available (MemAvailable in /proc/meminfo). The largest parts:";
    double covered = 0.0;
    for (size_t i = 0; i < by_size.size() && i < 3; ++i) {
      const auto& it = *by_size[i];
      s << (i ? ";" : "") << " " << it.what << " " << format_bytes(it.bytes) << " (" << it.detail << "; change ";
      for (size_t j = 0; j < it.keys.size(); ++j) s << (j ? ", " : "") << it.keys[j];
      s << ")";
      covered += it.bytes;
      if (covered >= 0.9 * need) break;
    }
    s << ". Run with --force to start anyway.";
    throw InputError("resources: " + s.str());
  }
  const double secs = e.seconds();
  if (secs > kMaxSeconds) {
    const ResourceItem* slow = nullptr;
    for (const auto& i : e.items)
      if (!slow || i.seconds > slow->seconds) slow = &i;
    std::ostringstream s;
    s << "this run would take about " << format_duration(secs) << " (" << std::setprecision(3) << secs / 86400.0
      << " days), beyond the " << kMaxSeconds / 86400.0 << "-day limit; most of it: " << slow->what << " ("
      << slow->detail << "; change ";
    for (size_t j = 0; j < slow->keys.size(); ++j) s << (j ? ", " : "") << slow->keys[j];
    s << "). Run with --force to start anyway.";
    throw InputError("resources: " + s.str());
  }
}


}  // namespace pirl::io
