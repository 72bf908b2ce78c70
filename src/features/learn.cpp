#include "features/learn.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <memory>
#include <optional>
#include <sstream>

#include "core/checkpoint.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/interrupt.hpp"
#include "core/lbfgs.hpp"
#include "core/progress.hpp"
#include "core/rng.hpp"
#include "core/rng_streams.hpp"
#include "core/timer.hpp"
#include "models/jet.hpp"
#include "reduction/coefficients.hpp"

namespace pirl::features {

namespace {

// Normalisers are part of the graph (not detached): the loss is then exactly
// invariant to p_i -> s·p_i, and its gradient has no component along s.
at::Tensor drift_scale(const at::Tensor& d) { return d.pow(2).mean() + 1e-12; }

// Mean over feature pairs of the squared cross-diffusion cosine
// (∇p_iᵀσσᵀ∇p_j)² / (a_i a_j): zero when the features are independent 1-D
// processes, as the reduction (and its exactness check) requires.
at::Tensor cross_term(const reduction::FeatureCoefficients& co, const at::Tensor& sigma) {
  const size_t k = co.grad.size();
  at::Tensor total = torch::zeros({}, sigma.options());
  if (k < 2) return total;
  std::vector<at::Tensor> gs;
  for (const auto& g : co.grad) gs.push_back(torch::mm(g, sigma));
  int pairs = 0;
  for (size_t i = 0; i < k; ++i)
    for (size_t j = i + 1; j < k; ++j, ++pairs)
      total = total + ((gs[i] * gs[j]).sum(1).pow(2) /
                       (gs[i].pow(2).sum(1) * gs[j].pow(2).sum(1)).clamp_min(1e-30)).mean();
  return total / double(pairs);
}

// (1/k) Σ_i Var(a_i)/ā_i² over the batch.
at::Tensor unit_term(const reduction::FeatureCoefficients& co) {
  const int64_t k = co.a.size(1);
  at::Tensor total = torch::zeros({}, co.a.options());
  for (int64_t i = 0; i < k; ++i) {
    const at::Tensor a = co.a.select(1, i);
    total = total + (a - a.mean()).pow(2).mean() / a.mean().pow(2).clamp_min(1e-30);
  }
  return total / double(k);
}

// The optional terms added to a comparison-theorem loss.
at::Tensor with_terms(at::Tensor total, const reduction::FeatureCoefficients& co, const at::Tensor& sigma,
                      const CtTerms& t) {
  if (t.w_cross > 0) total = total + t.w_cross * cross_term(co, sigma);
  if (t.w_unit > 0) total = total + t.w_unit * unit_term(co);
  return total;
}

// The first M rows of a seeded permutation of N, as an index tensor.
at::Tensor seeded_subset(int64_t N, int64_t M, uint64_t seed, uint64_t salt, const c10::Device& device) {
  std::vector<int64_t> perm = shuffled_indices(N, seed, salt);
  return torch::from_blob(perm.data(), {std::min(M, N)}, torch::kLong).clone().to(device);
}

}  // namespace

Eigen::MatrixXd sobol_box_states(const FeaturesOptions& o, int n, int64_t count, uint64_t seed) {
  constexpr int64_t kBits = 30;  // torch.quasirandom.SobolEngine.MAXBIT
  if (n < 1 || n > 21201) throw std::invalid_argument("sobol_box_states: 1 <= n <= 21201");
  if (count < 1) throw std::invalid_argument("sobol_box_states: count >= 1");
  if (int64_t(o.lower.size()) != n || int64_t(o.upper.size()) != n)
    throw std::invalid_argument("sobol_box_states: the box needs n bounds");
  at::Tensor state = torch::zeros({n, kBits}, torch::kLong);
  at::_sobol_engine_initialize_state_(state, n);
  // Scramble: a random lower-triangular binary matrix per dimension (unit
  // diagonal, so it is invertible and the net property is kept) and a random
  // digital shift, which is also the first point.
  RandomStream rng(seed, streams::kSobolScramble);
  auto bit = [&] { return rng.uniform() < 0.5 ? int64_t(1) : int64_t(0); };
  std::vector<int64_t> shift(size_t(n), 0), ltm(size_t(n * kBits * kBits), 0);
  for (int64_t d = 0; d < n; ++d) {
    for (int64_t b = 0; b < kBits; ++b) shift[size_t(d)] |= bit() << b;
    for (int64_t i = 0; i < kBits; ++i)
      for (int64_t j = 0; j <= i; ++j) ltm[size_t((d * kBits + i) * kBits + j)] = j == i ? 1 : bit();
  }
  at::_sobol_engine_scramble_(state, torch::from_blob(ltm.data(), {n, kBits, kBits}, torch::kLong).clone(), n);
  at::Tensor quasi = torch::from_blob(shift.data(), {n}, torch::kLong).clone();
  at::Tensor U = quasi.to(torch::kFloat64).div(double(int64_t(1) << kBits)).view({1, n});
  if (count > 1) {
    auto drawn = at::_sobol_engine_draw(quasi, count - 1, state, n, 0, torch::kFloat64);
    U = torch::cat({U, std::get<0>(drawn)}, 0);
  }
  U = U.contiguous();
  Eigen::MatrixXd X(count, n);
  const double* u = U.data_ptr<double>();
  for (int64_t r = 0; r < count; ++r)
    for (int64_t j = 0; j < n; ++j)
      X(r, j) = o.lower[size_t(j)] + (o.upper[size_t(j)] - o.lower[size_t(j)]) * u[r * n + j];
  return X;
}

PreimageBins preimage_bins(const at::Tensor& P, double eps_fraction) {
  PreimageBins b;
  at::Tensor Pd = P.detach().to(torch::kFloat64);
  for (int64_t i = 0; i < P.size(1); ++i) {
    at::Tensor v = Pd.select(1, i);
    // Appendix: ε_j = (1/5) · mean |ξ_{b+1} − ξ_b| over the batch, in batch
    // order (M ≈ 15 groups for N = 1000 states).
    double gap = v.size(0) > 1 ? (v.slice(0, 1) - v.slice(0, 0, -1)).abs().mean().item<double>() : 0.0;
    b.eps.push_back(std::max(eps_fraction * gap, 1e-300));
    b.origin.push_back(v.min().item<double>());
  }
  return b;
}

at::Tensor ct_loss_preimage(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                            const at::Tensor& P, const PreimageBins& bins, const CtTerms& terms) {
  const auto co = reduction::feature_coefficients(sde, sigma, X, P, /*create_graph=*/true);
  const int64_t k = P.size(1);
  at::Tensor total = torch::zeros({}, X.options());
  // A drift's violation over its mean square, or over its variance (drift_norm "variation").
  auto scale = [&](const at::Tensor& v) {
    return terms.by_variation ? (v - v.mean()).pow(2).mean() + 1e-30 : drift_scale(v);
  };
  for (int64_t i = 0; i < k; ++i) {
    at::Tensor id = ((P.select(1, i).detach().to(torch::kFloat64) - bins.origin[size_t(i)]) / bins.eps[size_t(i)])
                        .floor()
                        .to(torch::kLong);
    id = id - id.min();  // bins left of the stored origin (ξ̂ moved since the refresh)
    const int64_t G = id.max().item<int64_t>() + 1;
    at::Tensor cnt = torch::zeros({G}, X.options()).index_add_(0, id, torch::ones_like(P.select(1, i)));
    at::Tensor multi = cnt > 1.5;  // a group of one has no variation to measure
    const int64_t groups = multi.sum().item<int64_t>();
    if (groups == 0) continue;
    // Variation within each group after removing the group's linear trend in
    // p_i: a group is a slab of width ε, not a level set, and across the slab
    // a_i and a_ib_i may change with the level (a_ib_i = λξ does) without
    // violating Assumption 1. Without the trend the loss has an O(ε²) floor.
    const at::Tensor p = P.select(1, i).detach();
    auto gmean = [&](const at::Tensor& v) {
      return (torch::zeros({G}, X.options()).index_add_(0, id, v) / cnt.clamp_min(1)).index_select(0, id);
    };
    const at::Tensor pc = p - gmean(p);
    const at::Tensor pvar = gmean(pc * pc);
    auto within = [&](const at::Tensor& v) {
      at::Tensor dev = v - gmean(v);
      at::Tensor slope = gmean(dev * pc) / pvar.clamp_min(1e-30);
      at::Tensor res = dev - slope * pc;
      at::Tensor var = torch::zeros({G}, X.options()).index_add_(0, id, res.pow(2)) / cnt.clamp_min(1);
      return (var * multi).sum() / double(groups);
    };
    at::Tensor a = co.a.select(1, i), d = co.drift.select(1, i);
    total = total + within(a) / a.mean().pow(2) + within(d) / scale(d);
    if (terms.w_split > 0) {
      at::Tensor v = co.advection.select(1, i);
      total = total + terms.w_split * within(v) / scale(v);
    }
  }
  return with_terms(total / double(k), co, sigma, terms);
}

TangentialTerms tangential_terms_autograd(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                                          const at::Tensor& P, bool advection) {
  TangentialTerms t;
  t.co = reduction::feature_coefficients(sde, sigma, X, P, /*create_graph=*/true);
  auto grad_of = [&](const at::Tensor& v) -> at::Tensor {
    if (!v.requires_grad()) return {};  // constant: no variation at all
    return torch::autograd::grad({v.sum()}, {X}, {}, /*retain_graph=*/true, /*create_graph=*/true,
                                 /*allow_unused=*/true)[0];
  };
  for (int64_t i = 0; i < P.size(1); ++i) {
    t.grad_a.push_back(grad_of(t.co.a.select(1, i)));
    t.grad_drift.push_back(grad_of(t.co.drift.select(1, i)));
    t.grad_advection.push_back(advection ? grad_of(t.co.advection.select(1, i)) : at::Tensor());
  }
  return t;
}

TangentialTerms tangential_terms_jet(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                                     models::FeatureAutoencoder& model, at::Tensor* P) {
  torch::AutoGradMode on(true);
  const at::Tensor x = X.detach();
  const int64_t n = x.size(1);
  // z = (x - centre)·s: ∂_x = s ∂_z. With M = ½ (s sᵀ) ⊙ σσᵀ the jet's
  // M : ∇²_z p is ½ σσᵀ : ∇²_x p, and its z-gradient times s the x-gradient.
  const at::Tensor s = model->input_scale().to(x.scalar_type()).view({1, n});
  const at::Tensor Sigma = torch::mm(sigma, sigma.t());
  const at::Tensor M = 0.5 * torch::mm(s.t(), s) * Sigma;
  const models::EncoderJet jet = models::mlp_jet3_fused(model->encoder(), model->normalise(x).detach(), M);
  if (P) *P = jet.value;
  // The drift and its Jacobian J[b, j, k] = ∂f_j/∂x_k (no parameters: detached).
  at::Tensor f, J;
  {
    const at::Tensor xg = x.clone().requires_grad_(true);
    const at::Tensor fg = sde.drift_torch(xg);
    std::vector<at::Tensor> rows;
    for (int64_t j = 0; j < n; ++j) {
      at::Tensor r = fg.requires_grad() ? torch::autograd::grad({fg.select(1, j).sum()}, {xg}, {},
                                                                /*retain_graph=*/true, false, /*allow_unused=*/true)[0]
                                        : at::Tensor();
      rows.push_back(r.defined() ? r : torch::zeros_like(x));
    }
    f = fg.detach();
    J = torch::stack(rows, 1).detach();
  }
  const at::Tensor sv = s.view({1, 1, n});
  const at::Tensor Gx = jet.grad * sv;                                      // B×k×n
  const at::Tensor Hx = jet.hess * (sv.unsqueeze(3) * sv.unsqueeze(2));     // B×k×n×n
  const at::Tensor Ox = jet.op_grad * sv;                                   // ∇_x(½σσᵀ : ∇²p)
  TangentialTerms t;
  std::vector<at::Tensor> a_cols, d_cols, v_cols;
  for (int64_t i = 0; i < Gx.size(1); ++i) {
    const at::Tensor g = Gx.select(1, i), H = Hx.select(1, i);
    const at::Tensor Sg = torch::mm(g, Sigma);
    const at::Tensor adv = (g * f).sum(1);
    a_cols.push_back((g * Sg).sum(1));
    v_cols.push_back(adv);
    d_cols.push_back(adv + 0.5 * (H * Sigma).sum({1, 2}));
    const at::Tensor grad_adv =
        torch::bmm(H, f.unsqueeze(2)).squeeze(2) + torch::bmm(g.unsqueeze(1), J).squeeze(1);
    t.co.grad.push_back(g);
    t.grad_a.push_back(2.0 * torch::bmm(H, Sg.unsqueeze(2)).squeeze(2));
    t.grad_drift.push_back(grad_adv + Ox.select(1, i));
    t.grad_advection.push_back(grad_adv);
  }
  t.co.a = torch::stack(a_cols, 1);
  t.co.drift = torch::stack(d_cols, 1);
  t.co.advection = torch::stack(v_cols, 1);
  return t;
}

at::Tensor ct_loss_tangential(const TangentialTerms& t, const at::Tensor& sigma, double length,
                              const CtTerms& terms) {
  const auto& co = t.co;
  const int64_t k = co.a.size(1);
  at::Tensor total = torch::zeros({}, co.a.options());
  const at::Tensor zero = torch::zeros({}, co.a.options());
  const double l2 = length * length;
  for (int64_t i = 0; i < k; ++i) {
    const at::Tensor& G = co.grad[size_t(i)];
    at::Tensor ghat = G / G.norm(2, 1, true).clamp_min(1e-30);
    // Mean |P⊥∇v|²ℓ² and mean |∇v|²ℓ² over the batch (both zero for a constant v).
    auto perp2 = [&](const at::Tensor& g) -> std::pair<at::Tensor, at::Tensor> {
      if (!g.defined()) return {zero, zero};
      at::Tensor perp = g - (g * ghat).sum(1, true) * ghat;
      return {perp.pow(2).sum(1).mean() * l2, g.pow(2).sum(1).mean() * l2};
    };
    auto drift_part = [&](const at::Tensor& v, const at::Tensor& g) {
      auto [perp, whole] = perp2(g);
      return perp / (terms.by_variation ? whole + 1e-30 : drift_scale(v));
    };
    at::Tensor a = co.a.select(1, i), d = co.drift.select(1, i);
    total = total + perp2(t.grad_a[size_t(i)]).first / a.mean().pow(2) + drift_part(d, t.grad_drift[size_t(i)]);
    if (terms.w_split > 0)
      total = total + terms.w_split * drift_part(co.advection.select(1, i), t.grad_advection[size_t(i)]);
  }
  return with_terms(total / double(k), co, sigma, terms);
}

at::Tensor ct_loss_tangential(const systems::Sde& sde, const at::Tensor& sigma, const at::Tensor& X,
                              const at::Tensor& P, double length, const CtTerms& terms) {
  return ct_loss_tangential(tangential_terms_autograd(sde, sigma, X, P, terms.w_split > 0), sigma, length, terms);
}

Representation representation_error(const Eigen::MatrixXd& L, const Eigen::MatrixXd& R) {
  const Eigen::Index N = L.rows();
  if (N != R.rows() || N < L.cols() + 2) throw std::invalid_argument("representation_error: too few states");
  // Standardised columns and a constant: the affine map, well conditioned.
  Eigen::MatrixXd D(N, L.cols() + 1);
  for (Eigen::Index j = 0; j < L.cols(); ++j) {
    Eigen::VectorXd c = L.col(j).array() - L.col(j).mean();
    double s = std::sqrt(c.squaredNorm() / double(N));
    D.col(j) = s > 0 ? Eigen::VectorXd(c / s) : c;
  }
  D.col(L.cols()).setOnes();
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(D);
  Representation out;
  double sum = 0.0;
  for (Eigen::Index j = 0; j < R.cols(); ++j) {
    Eigen::VectorXd y = R.col(j);
    Eigen::VectorXd resid = y - D * qr.solve(y);
    const double mse = resid.squaredNorm() / double(N);
    const double var = (y.array() - y.mean()).square().sum() / double(N);
    const double rel = var > 0 ? std::sqrt(mse / var) : 0.0;
    out.per_feature_pct.push_back(100.0 * rel);
    out.mse.push_back(mse);
    sum += rel * rel;
  }
  out.pct = 100.0 * std::sqrt(sum / double(R.cols()));
  return out;
}

double reconstruction_error_pct(const Eigen::VectorXd& p, const Eigen::VectorXd& c) {
  const double nc = c.norm();
  return nc > 0 ? 100.0 * (p - c).norm() / nc : 100.0 * (p - c).norm();
}

namespace {

// f over row chunks of X, without gradients, concatenated. Chunks of a few
// thousand states keep a network's intermediates in cache: the 3-d study's
// 824,241 states at once (~330 MB per 100-wide layer) took ~10x longer,
// mostly in page faults.
template <class F>
at::Tensor by_chunks(const at::Tensor& X, F f) {
  constexpr int64_t kChunk = 8192;
  torch::NoGradGuard g;
  const int64_t N = X.size(0);
  if (N <= kChunk) return f(X);
  std::vector<at::Tensor> parts;
  for (int64_t i = 0; i < N; i += kChunk) parts.push_back(f(X.narrow(0, i, std::min(kChunk, N - i))));
  return torch::cat(parts);
}

}  // namespace

Eigen::MatrixXd encode(models::FeatureAutoencoder& model, const Eigen::MatrixXd& X) {
  return tensor_to_matrix(by_chunks(matrix_to_tensor(X, model->parameters().front().options()),
                                    [&](const at::Tensor& x) { return model->encode(x); }));
}

Eigen::VectorXd decode(models::FeatureAutoencoder& model, const Eigen::MatrixXd& XI) {
  return tensor_to_matrix(by_chunks(matrix_to_tensor(XI, model->parameters().front().options()),
                                    [&](const at::Tensor& x) { return model->decode(x); }))
      .col(0);
}

namespace {

// Module::to converts the parameters but not their gradients, and this
// LibTorch's Optimizer::zero_grad zeroes a gradient in place, keeping its
// dtype: a float32 gradient left on a widened parameter would round every
// later backward pass's gradient to float32 (and make a fresh run's refit
// differ from a resumed one's, whose parameters come without gradients).
// The gradients are dropped with the old dtype.
template <typename Module>
void retype(Module& module, c10::ScalarType dtype) {
  for (auto& p : module->parameters()) p.mutable_grad() = at::Tensor();
  module->to(dtype);
}

// What a finished polish leaves in the checkpoint written after it: a
// resume from there skips the polish (its encoder is in the checkpoint).
struct PolishRecord {
  int64_t requested = 0, iterations = 0, restarts = 0, states = 0;
  double before = 0.0, seconds = 0.0;
  int64_t decoder_every = 0;                        // polish_decoder_every asked (0 in older checkpoints)
  int64_t sampling = 0;                             // sampling_code: 0 "subset" (older checkpoints), 1 "sobol"
  int64_t project = 0;                              // polish_project (0 in older checkpoints)
  std::vector<std::array<double, 3>> decoder_rc;  // FeaturesTrainResult::polish_decoder_rc
};

// The checkpoints' payload: save_state's LibTorch archive; tied to the seed.
const CheckpointFormat kCheckpointFormat{"features", 1};

// PolishRecord::sampling of autoencoder.polish_sampling.
int64_t sampling_code(const FeaturesOptions& o) { return o.polish_sampling == PolishSampling::sobol ? 1 : 0; }

// adam_seconds: the Adam phase's seconds up to the checkpoint, over every
// invocation (a resumed run's train_s adds them).
std::string save_state(models::FeatureAutoencoder& model, torch::optim::Adam& opt, int64_t step,
                       const std::vector<std::array<double, 4>>& history, double adam_seconds,
                       const PolishRecord* polish = nullptr) {
  torch::serialize::OutputArchive ar;
  model->save(ar);
  torch::serialize::OutputArchive oa;
  opt.save(oa);
  ar.write("optimizer", oa);
  ar.write("step", torch::tensor(step, torch::kLong));
  std::vector<double> flat;
  for (const auto& h : history) flat.insert(flat.end(), h.begin(), h.end());
  ar.write("history", torch::tensor(flat, torch::kFloat64));
  ar.write("adam_seconds", torch::tensor(adam_seconds, torch::kFloat64));
  if (polish) {
    ar.write("polish", torch::tensor(std::vector<double>{double(polish->requested), double(polish->iterations),
                                                         double(polish->restarts), double(polish->states),
                                                         polish->before, polish->seconds,
                                                         double(polish->decoder_every), double(polish->sampling),
                                                          double(polish->project)},
                                     torch::kFloat64));
    std::vector<double> fits;
    for (const auto& f : polish->decoder_rc) fits.insert(fits.end(), f.begin(), f.end());
    ar.write("polish_decoder", torch::tensor(fits, torch::kFloat64));
  }
  std::ostringstream s;
  ar.save_to(s);
  return s.str();
}

struct LoadedState {
  int64_t step = 0;
  double adam_seconds = -1.0;  // -1: a checkpoint from before they were recorded
  std::optional<PolishRecord> polish;  // set when the checkpoint was written after the polish
};

LoadedState load_state(const std::string& bytes, models::FeatureAutoencoder& model, torch::optim::Adam& opt,
                       std::vector<std::array<double, 4>>& history) {
  torch::serialize::InputArchive ar;
  std::istringstream s(bytes);
  ar.load_from(s);
  model->load(ar);
  torch::serialize::InputArchive oa;
  ar.read("optimizer", oa);
  opt.load(oa);
  at::Tensor step, h, pr, fits;
  ar.read("step", step);
  ar.read("history", h);
  history.clear();
  auto hc = h.contiguous();
  for (int64_t i = 0; i + 3 < hc.numel(); i += 4)
    history.push_back({hc[i].item<double>(), hc[i + 1].item<double>(), hc[i + 2].item<double>(),
                       hc[i + 3].item<double>()});
  LoadedState st;
  st.step = step.item<int64_t>();
  at::Tensor adam_seconds;
  if (ar.try_read("adam_seconds", adam_seconds)) st.adam_seconds = adam_seconds.item<double>();
  if (ar.try_read("polish", pr)) {
    const auto v = pr.contiguous();
    PolishRecord rec;
    rec.requested = int64_t(v[0].item<double>());
    rec.iterations = int64_t(v[1].item<double>());
    rec.restarts = int64_t(v[2].item<double>());
    rec.states = int64_t(v[3].item<double>());
    rec.before = v[4].item<double>();
    rec.seconds = v[5].item<double>();
    if (v.numel() > 6) rec.decoder_every = int64_t(v[6].item<double>());
    if (v.numel() > 7) rec.sampling = int64_t(v[7].item<double>());
    if (v.numel() > 8) rec.project = int64_t(v[8].item<double>());
    st.polish = rec;
    if (ar.try_read("polish_decoder", fits)) {
      const auto f = fits.contiguous();
      for (int64_t i = 0; i + 2 < f.numel(); i += 3)
        st.polish->decoder_rc.push_back({f[i].item<double>(), f[i + 1].item<double>(), f[i + 2].item<double>()});
    }
  }
  return st;
}

// L-BFGS fits of the decoder alone to costs C at fixed features P, `starts`
// of them of `steps` iterations each (chunks of 20). The fit is non-convex:
// start 0 begins from the decoder as it is, start s > 0 from it with every
// parameter tensor jittered by `jitter` times its RMS (Gaussian, from
// RandomStream(seed, stream + s, tensor index)), and the decoder ends as the
// start with the lowest L_RC on P. `after(start, step, rc)` runs after every
// chunk (progress, interrupt checks). With `project` (refit_optimizer
// "varpro"), L-BFGS moves the hidden layers and OutputProjection solves the
// output layer.
//
// Variable projection (Golub & Pereyra) of a decoder's output layer, which
// the decoder's output is linear in: solve() sets it to the ridge
// least-squares solution on hidden activations H (normal equations with a
// ridge of kProjectRidge times their mean diagonal), and rc() is L_RC +
// ridge·|w|^2 at that solution, a function of the rest of the network
// alone. By the envelope theorem its gradient is the gradient at the solved
// output layer held fixed, so rc() computes the output with that layer
// detached (no gradient accumulates on it). L-BFGS then moves the other
// parameters only: the joint fit's minima include every (hidden, output)
// pair, the projected one only the hidden layers' minima, each at its best
// output layer. The normal equations square the conditioning: for float64.
//
// The hidden activations of a decoder of k inputs are nearly rank-deficient
// (cond(A) ~ 1e17 for features_3d's decoder [10, 100] on its polish states),
// so only the ridge bounds cond(G), at up to ~1e14, and the normal equations
// give the output layer to ~1e-3 relative (2.3e-3 against a QR solve there:
// experiments/analysis/projection_conditioning.py).
// L_RC is flat along that error, but the envelope gradient 2(Aw - C)w'/N
// that L-BFGS follows is not: it is off by as much. With `qr` (the polish's
// projection) the same ridge problem is solved by QR of
// [A/sqrt(N); sqrt(ridge) I] (cond up to ~1e7), and the gradient is the
// ridge problem's own. (It did not stop projected polishes that end early
// on a flat stretch, where an L-BFGS iteration gains less than its 1e-15
// tolerance: [16, 64, 128, 64, 16] seed 1 ended at ~940 of 4,000 iterations
// with the normal equations, at ~600 with QR.) The refit keeps the normal
// equations, and its results.
constexpr double kProjectRidge = 1e-12;

struct OutputProjection {
  models::PinnMlp dec;
  torch::nn::Linear out;  // the decoder's own output layer (a holder)
  bool qr = false;        // solve by QR of the augmented system (else the normal equations)

  explicit OutputProjection(models::PinnMlp& d, bool by_qr = false)
      : dec(d), out(d->layers().back()), qr(by_qr) {}

  std::vector<at::Tensor> hidden_parameters() const {
    std::vector<at::Tensor> ps;
    const auto& layers = dec->layers();
    for (size_t l = 0; l + 1 < layers.size(); ++l)
      for (const auto& p : layers[l]->parameters()) ps.push_back(p);
    return ps;
  }
  // Sets the output layer to the solution at H; returns ridge·|w|^2.
  // In float64 whatever the model's dtype (a float32 polish's too).
  double solve(const at::Tensor& H, const at::Tensor& C) {
    torch::NoGradGuard ng;
    const int64_t n = H.size(0), m = H.size(1);
    const at::Tensor Hd = H.detach().to(torch::kDouble);
    const at::Tensor A = torch::cat({Hd, torch::ones({n, 1}, Hd.options())}, 1);
    const at::Tensor Cd = C.to(torch::kDouble);
    at::Tensor w;  // (m+1) x q
    double ridge = 0.0;
    if (qr) {
      ridge = kProjectRidge * A.pow(2).sum().item<double>() / double(n * (m + 1));  // the mean diagonal of A'A/N
      const at::Tensor Aa = torch::cat({A / std::sqrt(double(n)), std::sqrt(ridge) * torch::eye(m + 1, A.options())}, 0);
      const at::Tensor Ca = torch::cat({Cd / std::sqrt(double(n)), torch::zeros({m + 1, Cd.size(1)}, Cd.options())}, 0);
      const auto [Q, R] = at::linalg_qr(Aa);
      w = at::linalg_solve_triangular(R, Q.t().mm(Ca), /*upper=*/true);
    } else {
      at::Tensor G = A.t().mm(A) / double(n);
      ridge = kProjectRidge * G.diagonal().mean().item<double>();
      G.diagonal().add_(ridge);
      w = at::linalg_solve(G, A.t().mm(Cd) / double(n));
    }
    out->weight.copy_(w.narrow(0, 0, m).t());
    out->bias.copy_(w.select(0, m));
    return ridge * w.pow(2).sum().item<double>();
  }
  // The projected L_RC of features P against costs C (solves first).
  at::Tensor rc(const at::Tensor& P, const at::Tensor& C) {
    const at::Tensor H = dec->hidden(P);
    const double penalty = solve(H, C);
    const at::Tensor y = torch::nn::functional::linear(H, out->weight.detach(), out->bias.detach());
    return (y - C).pow(2).mean() + penalty;
  }
};

struct DecoderFit {
  std::vector<double> start_rc;  // L_RC at the end of each start
  int64_t kept = 1;              // 1-based
  int64_t steps = 0, lbfgs_restarts = 0;
};

DecoderFit fit_decoder_starts(models::PinnMlp& dec, const at::Tensor& P, const at::Tensor& C, int64_t steps,
                              int64_t starts, double jitter, uint64_t seed, uint64_t stream,
                              const std::function<void(int64_t, int64_t, double)>& after, bool project = false) {
  DecoderFit fit;
  auto params = dec->parameters();
  OutputProjection proj(dec);
  const std::vector<at::Tensor> moved = project ? proj.hidden_parameters() : params;  // what L-BFGS moves
  auto rc_of = [&] { return project ? proj.rc(P, C) : (dec->forward(P) - C).pow(2).mean(); };
  auto snapshot = [&] {
    torch::NoGradGuard ng;
    std::vector<at::Tensor> copy;
    for (const auto& p : params) copy.push_back(p.detach().clone());
    return copy;
  };
  const std::vector<at::Tensor> start = snapshot();
  std::vector<at::Tensor> best;
  for (int64_t st = 0; st < starts; ++st) {
    if (st > 0) {
      torch::NoGradGuard ng;
      for (size_t i = 0; i < params.size(); ++i) {
        RandomStream rs(seed, stream + uint64_t(st), i);
        std::vector<double> noise(size_t(start[i].numel()));
        for (auto& x : noise) x = rs.normal();
        const double rms = start[i].pow(2).mean().sqrt().item<double>();
        params[i].copy_(start[i] +
                        jitter * rms * torch::tensor(noise, start[i].options()).view(start[i].sizes()));
      }
    }
    const LbfgsRun run = run_lbfgs(
        moved, steps, 20,
        [&]() -> torch::Tensor {
          at::Tensor l = rc_of();
          l.backward();
          return l;
        },
        [&](int64_t step, double rc) { after(st, step, rc); });
    fit.lbfgs_restarts += run.restarts;
    fit.steps += run.iterations;
    // At the final parameters (the last closure call may have been a line-search trial).
    double rc = 0.0;
    {
      torch::NoGradGuard ng;
      if (project) proj.solve(dec->hidden(P), C);  // the output layer of the final hidden layers
      rc = (dec->forward(P) - C).pow(2).mean().item<double>();
    }
    fit.start_rc.push_back(rc);
    if (best.empty() || rc < fit.start_rc[size_t(fit.kept - 1)]) {
      fit.kept = st + 1;
      best = snapshot();
    }
  }
  torch::NoGradGuard ng;
  for (size_t i = 0; i < params.size(); ++i) params[i].copy_(best[i]);
  return fit;
}

}  // namespace

bool tangential_by_jet(const FeaturesOptions& o, int64_t n, c10::Device device, std::ostream* log) {
  if (o.derivatives == models::Derivatives::autograd) return false;
  const bool used = o.loss == FeatureLoss::tangential || (o.loss != FeatureLoss::none && o.polish_steps > 0);
  std::string why;
  if (!device.is_cpu())
    why = "the fused jet runs on the CPU only, the device is " + device.str();
  else if (models::jet3_supports(o.activation, n, &why))
    return true;
  if (o.derivatives == models::Derivatives::jet)
    throw InputError("autoencoder.derivatives: \"jet\" does not support this encoder (" + why +
                     "); use \"autograd\" or \"auto\"");
  if (used && log) *log << "note: autoencoder.derivatives: the fused jet does not support this encoder (" << why
                        << "); the tangential loss uses autograd\n";
  return false;
}

namespace {

// A checkpoint written after the polish serves only a resume that asks the same polish.
void check_same_polish(const PolishRecord& p, const FeaturesOptions& o, const std::filesystem::path& dir) {
  auto same = [&](bool ok, const std::string& holds, const std::string& asks, const std::string& key) {
    if (!ok)
      throw InputError("--resume: the checkpoint in " + dir.string() + " holds a polish " + holds +
                       ", the config asks " + asks + " (autoencoder." + key + "); a resume continues the same run");
  };
  same(p.requested == o.polish_steps, "of " + std::to_string(p.requested) + " iterations",
       std::to_string(o.polish_steps), "polish_steps");
  same(p.project == int64_t(o.polish_project), p.project ? "with the projected output layer" : "without the projection",
       o.polish_project ? "true" : "false", "polish_project");
  same(p.decoder_every == o.polish_decoder_every,
       "with a decoder fit every " + std::to_string(p.decoder_every) + " iterations",
       std::to_string(o.polish_decoder_every), "polish_decoder_every; 0: none");
  same(p.sampling == sampling_code(o), std::string("on ") + (p.sampling ? "Sobol" : "subset") + " states",
       std::string("\"") + enum_name(o.polish_sampling) + "\"", "polish_sampling");
}

// Algorithm 1 as a type: the autoencoder and its Adam state, the loss, the
// Adam phase over seeded minibatches, the L-BFGS polish and the checkpoints.
class FeatureTrainer {
 public:
  FeatureTrainer(const systems::Sde& sde, const FeaturesOptions& o, const FeaturesData& data, const RunContext& ctx,
                 const FeaturesTrainControl& control);
  FeaturesTrainResult run();

 private:
  struct LossTerms {
    at::Tensor total, rc, ct;
  };
  // The loss of states X (which require grad) with costs c; the preimage
  // groups are recomputed from these states' features when refresh is set.
  LossTerms loss_of(const at::Tensor& X, const at::Tensor& c, bool refresh, double ramp, FeatureLoss kind,
                    double w_rc);
  void resume();
  void adam_phase();
  void polish();
  void polish_states(c10::ScalarType dtype, at::Tensor& X, at::Tensor& c) const;
  void fit_decoder(const at::Tensor& X, const at::Tensor& c, int64_t done);
  void restore_polish(const PolishRecord& p);
  double adam_seconds() const;
  void checkpoint(int64_t step, const PolishRecord* polish = nullptr);
  void interrupt_now(int64_t step, bool polishing);
  static void check_finite(int64_t step, double lv, double rv, double cv, const char* hint);

  const systems::Sde& sde_;
  const FeaturesOptions& o_;
  const FeaturesData& data_;
  const RunContext& ctx_;
  const FeaturesTrainControl& control_;
  const int n_;
  const c10::ScalarType dtype_;
  FeaturesTrainResult res_;
  torch::TensorOptions opts_;  // every tensor of the training lives on the run's device
  std::unique_ptr<torch::optim::Adam> opt_;
  at::Tensor sigma_;  // float64 during a float64 polish
  double length_ = 0.0;
  at::Tensor Xall_, Call_;
  int64_t N_ = 0, B_ = 0, per_epoch_ = 0, total_ = 0;
  std::optional<CheckpointFile> ckpt_;  // control.dir/checkpoint.pt (and .prev.pt), or none
  int64_t start_ = 0;
  std::optional<PolishRecord> polished_;  // a resume from the checkpoint written after the polish
  Stopwatch clock_;                       // this invocation's training
  // The Adam seconds so far: earlier invocations' and this one's (until
  // adam_end_ is set at the Adam phase's end).
  double adam_end_ = -1.0;
  PreimageBins bins_;
  CtTerms terms_;
  bool jet3_ = false;                          // the tangential loss by the fused jet (tangential_by_jet)
  std::optional<OutputProjection> projection_;  // set during a projected polish (polish_project)
};

FeatureTrainer::FeatureTrainer(const systems::Sde& sde, const FeaturesOptions& o, const FeaturesData& data,
                               const RunContext& ctx, const FeaturesTrainControl& control)
    : sde_(sde), o_(o), data_(data), ctx_(ctx), control_(control), n_(sde.dim()),
      dtype_(o.dtype == FloatType::float64 ? torch::kFloat64 : torch::kFloat32),
      terms_{o.w_cross, o.w_unit, o.w_split, o.drift_norm == DriftNorm::variation} {
  models::AutoencoderOptions ao;
  ao.n = n_;
  ao.k = o.k;
  ao.encoder = o.encoder;
  ao.decoder = o.decoder;
  ao.activation = o.activation;
  ao.lower = o.lower;
  ao.upper = o.upper;
  ao.seed = ctx.seed;  // the initial weights: no global generator state
  res_.model = models::FeatureAutoencoder(ao);
  opts_ = run_options(ctx, dtype_);
  res_.model->to(opts_.device(), dtype_);
  opt_ = std::make_unique<torch::optim::Adam>(res_.model->parameters(), torch::optim::AdamOptions(o.lr));

  sigma_ = matrix_to_tensor(sde.sigma().matrix(), opts_);
  for (size_t j = 0; j < o.lower.size(); ++j) length_ += std::pow(0.5 * (o.upper[j] - o.lower[j]), 2);
  length_ = std::sqrt(length_ / double(o.lower.size()));
  Xall_ = matrix_to_tensor(data.train, opts_);
  Call_ = matrix_to_tensor(data.c_train, opts_);
  N_ = Xall_.size(0);
  B_ = std::min<int64_t>(o.batch, N_);
  per_epoch_ = std::min<int64_t>(o.iterations, std::max<int64_t>(1, N_ / B_));
  total_ = o.epochs * per_epoch_;
  if (!control.dir.empty()) ckpt_.emplace(control.dir / "checkpoint.pt", kCheckpointFormat);
}

FeaturesTrainResult FeatureTrainer::run() {
  if (control_.resume) resume();
  clock_.reset();
  // The tangential loss by the encoder's fused third-order jet where it
  // applies (autoencoder.derivatives), else by nested autograd.
  jet3_ = tangential_by_jet(o_, n_, opts_.device(), ctx_.log);
  adam_phase();
  // Polish: L-BFGS over one seeded subset of the training states (Adam's
  // minibatch noise floor stops short of the minimum, where L_CT vanishes
  // for exact features). A run resumed from the Adam steps' checkpoint
  // redoes the polish (interrupt_now); one resumed from the polish's own
  // checkpoint skips it.
  const double adam_s = clock_.seconds();
  adam_end_ = adam_s;
  res_.adam_s = adam_s;
  if (polished_) {  // the checkpoint's model is the polished one
    restore_polish(*polished_);
    return res_;
  }
  if (o_.polish_steps > 0) polish();
  res_.polish_s = clock_.seconds() - adam_s;
  res_.train_s = adam_seconds() + res_.polish_s;
  if (o_.polish_steps > 0) {
    const PolishRecord rec{o_.polish_steps,      res_.polish_steps,  res_.polish_restarts,
                           res_.polish_states,   res_.polish_before, res_.polish_s,
                           o_.polish_decoder_every, sampling_code(o_), int64_t(o_.polish_project),
                           res_.polish_decoder_rc};
    checkpoint(total_, &rec);
  }
  return res_;
}

void FeatureTrainer::resume() {
  if (!ckpt_) throw InputError("--resume: no run directory to resume from");
  LoadedState st;
  auto accept = [&](const std::string& payload) -> std::string {
    try {
      st = load_state(payload, res_.model, *opt_, res_.history);
    } catch (const c10::Error& e) {
      std::string w = e.what_without_backtrace();
      return "does not match this configuration (" + w.substr(0, w.find('\n')) + ")";
    }
    return {};
  };
  auto explain = [&](uint64_t written) {
    return "written with seed " + std::to_string(written) + ", this run uses seed " + std::to_string(ctx_.seed);
  };
  const LoadedCheckpoint c = ckpt_->load(ctx_.seed, accept, explain);
  if (!c.passed_over.empty())
    *ctx_.log << "features: note: " << c.passed_over << "; resuming from " << c.path.filename().string() << " (step "
              << st.step << ")\n";
  start_ = st.step;
  polished_ = st.polish;
  if (polished_) check_same_polish(*polished_, o_, control_.dir);
  res_.resumed_from = start_;
  res_.adam_s_before = st.adam_seconds;
}

double FeatureTrainer::adam_seconds() const {
  return std::max(0.0, res_.adam_s_before) + (adam_end_ >= 0 ? adam_end_ : clock_.seconds());
}

void FeatureTrainer::checkpoint(int64_t step, const PolishRecord* polish) {
  if (ckpt_) ckpt_->save(save_state(res_.model, *opt_, step, res_.history, adam_seconds(), polish), ctx_.seed);
}

FeatureTrainer::LossTerms FeatureTrainer::loss_of(const at::Tensor& X, const at::Tensor& c, bool refresh,
                                                  double ramp, FeatureLoss kind, double w_rc) {
  at::Tensor P;
  TangentialTerms tangential;
  const bool by_jet = kind == FeatureLoss::tangential && jet3_;
  if (by_jet)
    tangential = tangential_terms_jet(sde_, sigma_, X, res_.model, &P);
  else
    P = res_.model->encode(X);
  at::Tensor rc = projection_ ? projection_->rc(P, c) : (res_.model->decode(P) - c).pow(2).mean();
  at::Tensor ct = torch::zeros({}, X.options());
  if (kind == FeatureLoss::preimage) {
    if (refresh) bins_ = preimage_bins(P, o_.eps_fraction);
    ct = ct_loss_preimage(sde_, sigma_, X, P, bins_, terms_);
  } else if (kind == FeatureLoss::tangential) {
    ct = by_jet ? ct_loss_tangential(tangential, sigma_, length_, terms_)
                : ct_loss_tangential(sde_, sigma_, X, P, length_, terms_);
  }
  return LossTerms{w_rc * rc + ramp * o_.w_ct * ct, rc, ct};
}

void FeatureTrainer::check_finite(int64_t step, double lv, double rv, double cv, const char* hint) {
  if (std::isfinite(lv)) return;
  std::ostringstream m;
  m << "features: non-finite loss at step " << step << " (L_RC = " << rv << ", L_CT = " << cv << "); " << hint;
  throw RuntimeFailure(m.str());
}

// In the Adam phase the checkpoint is written at the interrupted step; in
// the polish it is left at the end of the Adam phase (written there), so
// --resume redoes the whole polish and gives the uninterrupted result. The
// polish's end writes another, from which a resume skips the polish.
void FeatureTrainer::interrupt_now(int64_t step, bool polishing) {
  if (const int sig = ctx_.interrupted()) {
    if (!polishing) checkpoint(step);
    throw Interrupted(sig, std::string("features: ") + (polishing ? "polish" : "training") + " interrupted by " +
                               signal_name(sig) + " at step " + std::to_string(step) +
                               (!ckpt_ ? std::string()
                                : polishing ? "; the checkpoint holds the end of the Adam steps, rerun with --resume "
                                              "to redo the polish"
                                            : "; checkpoint written, rerun with --resume to continue"));
  }
}

void FeatureTrainer::adam_phase() {
  Progress progress("features", total_, "steps", *ctx_.log, 1.0, ctx_.progress, start_);
  std::vector<int64_t> perm;
  int64_t perm_epoch = -1;
  for (int64_t step = start_; step < total_; ++step) {
    const int64_t epoch = step / per_epoch_, it = step % per_epoch_;
    if (epoch != perm_epoch) {  // a seeded permutation per epoch
      perm = shuffled_indices(N_, ctx_.seed, streams::kMinibatch + uint64_t(epoch));
      perm_epoch = epoch;
    }
    at::Tensor idx = torch::from_blob(perm.data() + it * B_, {B_}, torch::kLong).clone().to(Xall_.device());
    at::Tensor X = Xall_.index_select(0, idx).requires_grad_(true);
    at::Tensor c = Call_.index_select(0, idx);
    // Geometric learning-rate decay lr -> lr_final.
    const double lr = o_.lr * std::pow(o_.lr_final / o_.lr, total_ > 1 ? double(step) / double(total_ - 1) : 0.0);
    for (auto& g : opt_->param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);

    opt_->zero_grad();
    const double ramp = o_.ct_warmup > 0 ? std::min(1.0, double(step + 1) / (o_.ct_warmup * double(total_))) : 1.0;
    const bool refresh = bins_.empty() || step % o_.refresh == 0;
    const LossTerms L = loss_of(X, c, refresh, ramp, o_.loss, o_.w_rc);
    const double lv = L.total.item<double>(), rv = L.rc.item<double>(), cv = L.ct.item<double>();
    check_finite(step + 1, lv, rv, cv, "lower autoencoder.lr or use float64");
    L.total.backward();
    opt_->step();
    res_.history.push_back({double(step + 1), lv, rv, cv});
    if (control_.checkpoint_every > 0 && (step + 1) % control_.checkpoint_every == 0) checkpoint(step + 1);
    interrupt_now(step + 1, false);
    std::ostringstream extra;
    extra.precision(3);
    extra << "loss " << lv << "  L_RC " << rv << "  L_CT " << cv;
    progress.update(step + 1, extra.str());
  }
  progress.finish();
  if (!polished_) checkpoint(total_);
  res_.steps = total_;
}

// The result of a polish that the resumed checkpoint holds.
void FeatureTrainer::restore_polish(const PolishRecord& p) {
  res_.polish_steps = p.iterations;
  res_.polish_restarts = p.restarts;
  res_.polish_states = p.states;
  res_.polish_before = p.before;
  res_.polish_s = p.seconds;
  res_.polish_decoder_rc = p.decoder_rc;
  res_.train_s = adam_seconds() + p.seconds;
  *ctx_.log << "features: the checkpoint holds the finished polish (" << p.iterations
            << " L-BFGS iterations); resuming after it\n";
}

// The polish's states and costs, in its dtype: the caller's own
// (FeaturesData::polish, polish_sampling "sobol") or a seeded subset of the
// training states.
void FeatureTrainer::polish_states(c10::ScalarType dt, at::Tensor& X, at::Tensor& c) const {
  if (o_.polish_sampling == PolishSampling::sobol) {
    if (data_.polish.rows() == 0 || data_.polish.rows() != data_.c_polish.size())
      throw std::logic_error("train_features: polish_sampling \"sobol\" needs FeaturesData::polish and c_polish");
    X = matrix_to_tensor(data_.polish, opts_).to(dt).requires_grad_(true);
    c = matrix_to_tensor(data_.c_polish, opts_).to(dt);
  } else {
    const at::Tensor idx = seeded_subset(N_, o_.polish_states, ctx_.seed, streams::kPolishSubset, Xall_.device());
    X = Xall_.index_select(0, idx).to(dt).requires_grad_(true);
    c = Call_.index_select(0, idx).to(dt);
  }
}

// polish_decoder_every: the decoder alone, fitted by L-BFGS to these
// states' cost with the encoder's current features held fixed. Joint
// L-BFGS leaves the decoder's misfit far above what the features allow
// (the refit after a polish lowers it 8-30x), and that misfit, not the
// features' own deficit, is what L_RC's gradient then pulls the encoder
// by. The polish's L-BFGS then starts afresh (run_lbfgs, `after`
// returning true).
void FeatureTrainer::fit_decoder(const at::Tensor& X, const at::Tensor& c, int64_t done) {
  at::Tensor P;
  {
    torch::NoGradGuard ng;
    P = res_.model->encode(X);
  }
  const double before = (res_.model->decode(P) - c).pow(2).mean().item<double>();
  const uint64_t stream = streams::kPolishDecoderFit + 1024ULL * uint64_t(res_.polish_decoder_rc.size());
  const DecoderFit fit = fit_decoder_starts(res_.model->decoder(), P, c, o_.polish_decoder_steps,
                                            o_.polish_decoder_starts, o_.refit_jitter, ctx_.seed, stream,
                                            [&](int64_t, int64_t, double) { interrupt_now(total_ + done, true); });
  res_.polish_decoder_rc.push_back({double(total_ + done), before, fit.start_rc[size_t(fit.kept - 1)]});
}

// L-BFGS on the same loss. Its comparison-theorem term is the tangential
// one whatever the Adam phase used (unless that was "none"): L-BFGS line-
// searches the function whose gradient it follows, and the preimage loss is
// piecewise in θ (states change groups) with a surrogate gradient (the
// groups' trends use detached features).
void FeatureTrainer::polish() {
  // polish_dtype "float64" on a float32 run: the model, the states and σ
  // are widened for the polish and return to the run's dtype after it.
  const auto pdtype = polish_dtype(o_) == FloatType::float64 ? torch::kFloat64 : torch::kFloat32;
  const bool widened = pdtype != dtype_;
  if (widened) {
    retype(res_.model, pdtype);
    sigma_ = sigma_.to(pdtype);
  }
  at::Tensor X, c;
  polish_states(pdtype, X, c);
  res_.polish_states = X.size(0);
  const FeatureLoss kind = o_.loss == FeatureLoss::none ? FeatureLoss::none : FeatureLoss::tangential;
  const double w_rc = polish_w_rc(o_);
  bool first = true;
  double rv = 0.0, cv = 0.0, lv = 0.0;
  Progress progress("polish", o_.polish_steps, "iterations", *ctx_.log, 1.0, ctx_.progress);
  std::vector<at::Tensor> moved = res_.model->parameters();
  if (o_.polish_project) {
    projection_.emplace(res_.model->decoder(), /*by_qr=*/true);
    moved = res_.model->encoder()->parameters();
    for (const auto& p : projection_->hidden_parameters()) moved.push_back(p);
  }
  const LbfgsRun run = run_lbfgs(
      moved, o_.polish_steps, 20,
      [&]() -> torch::Tensor {
        const LossTerms L = loss_of(X, c, /*refresh=*/false, 1.0, kind, w_rc);
        lv = L.total.item<double>();
        if (first) res_.polish_before = lv;
        first = false;
        rv = L.rc.item<double>();
        cv = L.ct.item<double>();
        if (std::isfinite(lv)) L.total.backward();
        return L.total.detach();
      },
      [&](int64_t done, double) {
        check_finite(total_ + done, lv, rv, cv, "the polish diverged; lower autoencoder.polish_steps or use float64");
        res_.history.push_back({double(total_ + done), lv, rv, cv});
        interrupt_now(total_ + done, true);
        std::ostringstream extra;
        extra.precision(3);
        extra << "loss " << lv << "  L_RC " << rv << "  L_CT " << cv;
        // At the first chunk end at or past each multiple of polish_decoder_every.
        const bool fit = o_.polish_decoder_every > 0 &&
                         done / o_.polish_decoder_every > int64_t(res_.polish_decoder_rc.size());
        if (fit) {
          fit_decoder(X, c, done);
          extra << "  decoder fit L_RC " << res_.polish_decoder_rc.back()[1] << " -> "
                << res_.polish_decoder_rc.back()[2];
        }
        progress.update(done, extra.str());
        return fit;
      });
  progress.finish();
  const int64_t done = run.iterations;
  res_.polish_restarts = run.restarts;
  // The last closure call may have been a line-search trial point: the
  // history's last row is the loss at the final parameters.
  const LossTerms L = loss_of(X, c, /*refresh=*/false, 1.0, kind, w_rc);
  projection_.reset();  // the output layer stays at the final evaluation's solution
  res_.history.back() = {double(total_ + done), L.total.item<double>(), L.rc.item<double>(), L.ct.item<double>()};
  res_.polish_steps = done;
  if (widened) {
    retype(res_.model, dtype_);
    sigma_ = sigma_.to(dtype_);
  }
}

}  // namespace

FeaturesTrainResult train_features(const systems::Sde& sde, const FeaturesOptions& o, const FeaturesData& data,
                                   const RunContext& ctx, const FeaturesTrainControl& control) {
  return FeatureTrainer(sde, o, data, ctx, control).run();
}

RefitSummary refit_decoder(models::FeatureAutoencoder& model, const FeaturesOptions& o, const FeaturesData& data,
                           const RunContext& ctx) {
  RefitSummary s;
  Stopwatch clock;
  const auto opts = model->parameters().front().options().requires_grad(false);
  const at::Tensor Call = matrix_to_tensor(data.c_train, opts).reshape({-1, 1});
  const at::Tensor Pall =
      by_chunks(matrix_to_tensor(data.train, opts), [&](const at::Tensor& x) { return model->encode(x); });
  auto full_rc = [&] {
    const at::Tensor r = by_chunks(Pall, [&](const at::Tensor& p) { return model->decode(p); }) - Call;
    return r.pow(2).mean().item<double>();
  };
  s.rc_before = full_rc();
  auto interrupted = [&](int64_t step) {
    if (const int sig = ctx.interrupted())
      throw Interrupted(sig, "features: decoder refit interrupted by " + signal_name(sig) + " at step " +
                                 std::to_string(step));
  };
  const int64_t N = Pall.size(0);
  const bool lbfgs = o.refit_by_lbfgs();
  Progress progress("refit", o.refit_steps * (lbfgs ? o.refit_starts : 1), "steps", *ctx.log, 1.0, ctx.progress);
  if (lbfgs) {
    // One seeded subset, full batch: the k-dimensional fit is cheap, and
    // L-BFGS runs it to convergence (chunks of 20 iterations between
    // progress lines and interrupt checks).
    const at::Tensor idx = seeded_subset(N, o.refit_states, ctx.seed, streams::kRefit, Pall.device());
    // In float64: near its minimum a float32 L_RC over 20,000 states is at
    // its rounding floor, where the line searches find no decrease and the
    // fit stops short (at 5e-6 or 9e-6, depending on rounding elsewhere).
    // The decoder is small; it returns to the run's dtype afterwards.
    const auto dtype = Pall.scalar_type();
    auto dec = model->decoder();
    retype(dec, torch::kDouble);
    const at::Tensor P = Pall.index_select(0, idx).to(torch::kDouble), C = Call.index_select(0, idx).to(torch::kDouble);
    const DecoderFit fit = fit_decoder_starts(
        dec, P, C, o.refit_steps, o.refit_starts, o.refit_jitter, ctx.seed, streams::kRefitStarts,
        [&](int64_t st, int64_t step, double rc) {
          interrupted(step);
          std::ostringstream extra;
          extra.precision(3);
          extra << "L_RC " << rc;
          if (o.refit_starts > 1) extra << "  start " << st + 1 << "/" << o.refit_starts;
          progress.update(st * o.refit_steps + step, extra.str());
        },
        o.refit_optimizer == RefitOptimizer::varpro);
    s.lbfgs_restarts = fit.lbfgs_restarts;
    s.steps = fit.steps;
    s.start_rc = fit.start_rc;
    s.start_kept = fit.kept;
    retype(dec, dtype);
  } else {
    torch::optim::Adam opt(model->decoder()->parameters(), torch::optim::AdamOptions(o.refit_lr));
    const int64_t B = std::min<int64_t>(o.batch, N), per_epoch = std::max<int64_t>(1, N / B);
    std::vector<int64_t> perm;
    for (int64_t step = 0; step < o.refit_steps; ++step) {
      const int64_t epoch = step / per_epoch, it = step % per_epoch;
      if (it == 0) perm = shuffled_indices(N, ctx.seed, streams::kRefit + uint64_t(epoch));
      at::Tensor idx = torch::from_blob(perm.data() + it * B, {B}, torch::kLong).clone().to(Pall.device());
      const double lr =
          o.refit_lr * std::pow(1e-2, o.refit_steps > 1 ? double(step) / double(o.refit_steps - 1) : 0.0);
      for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
      opt.zero_grad();
      at::Tensor rc = (model->decode(Pall.index_select(0, idx)) - Call.index_select(0, idx)).pow(2).mean();
      rc.backward();
      opt.step();
      interrupted(step + 1);
      if ((step + 1) % 50 == 0 || step + 1 == o.refit_steps) {
        std::ostringstream extra;
        extra.precision(3);
        extra << "L_RC " << rc.item<double>();
        progress.update(step + 1, extra.str());
      }
    }
    s.steps = o.refit_steps;
  }
  progress.finish();
  s.rc_after = full_rc();
  s.train_s = clock.seconds();
  return s;
}

}  // namespace pirl::features
