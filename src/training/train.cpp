#include "training/train.hpp"

#include <csignal>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/checked_file.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/interrupt.hpp"
#include "core/lbfgs.hpp"
#include "core/progress.hpp"
#include "core/rng.hpp"
#include "core/timer.hpp"
#include "parallel/communicator.hpp"
#include "pde/pde.hpp"
#include "training/fused_adam.hpp"

namespace pirl::training {

namespace {

constexpr double kTimeTol = 1e-9;

bool near(double a, double b, double scale = 1.0) { return std::abs(a - b) <= kTimeTol * std::max(1.0, scale); }

std::string resolve_output(const Domain& dom, const TrainOptions& o) {
  if (o.output != "auto") return o.output;
  return dom.model.problem == reduction::ProblemKind::value ? "value_exp" : "safety_linear";
}

std::string resolve_residual(const Domain& dom, const TrainOptions& o) {
  if (o.residual != "auto") return o.residual;
  return dom.model.problem == reduction::ProblemKind::value ? "log" : "plain";
}

std::string resolve_data_loss(const Domain& dom, const TrainOptions& o) {
  if (o.data_loss != "auto") return o.data_loss;
  return dom.model.problem == reduction::ProblemKind::value ? "relative" : "mse";
}

std::pair<double, double> pde_time_range(const Domain& dom, const TrainOptions& o) {
  if (o.pde_t.size() == 2) return {o.pde_t[0], o.pde_t[1]};
  return {dom.t_axis.front(), dom.t_axis.back()};
}

double radical_inverse(uint64_t i, uint64_t base) {
  double f = 1.0, r = 0.0;
  while (i > 0) {
    f /= double(base);
    r += f * double(i % base);
    i /= base;
  }
  return r;
}

// Collocation set number `epoch`: N points on box × [t_lo, t_hi], a pure
// function of (seed, epoch) so that a resumed run redraws the same set.
void collocation(const Domain& dom, const TrainOptions& o, uint64_t seed, int64_t epoch, Eigen::MatrixXd& X,
                 Eigen::VectorXd& T) {
  static const uint64_t primes[] = {2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47};
  const int k = dom.k(), d = k + 1;
  TORCH_CHECK(d <= 15, "collocation: at most 14 features");
  const int64_t n = o.collocation;
  auto [t_lo, t_hi] = pde_time_range(dom, o);
  RandomStream rs(seed, 0x434f4c4c00000000ULL + uint64_t(epoch));  // "COLL" + epoch
  std::vector<double> shift(static_cast<size_t>(d));
  for (auto& s : shift) s = rs.uniform();
  X.resize(n, k);
  T.resize(n);
  for (int64_t i = 0; i < n; ++i) {
    for (int j = 0; j < d; ++j) {
      double u = o.sampler == "random" ? rs.uniform() : radical_inverse(uint64_t(i + 1), primes[j]) + shift[size_t(j)];
      u -= std::floor(u);  // Cranley–Patterson rotation of the Halton points
      if (j < k) {
        double lo = dom.xi_axes[size_t(j)].front(), hi = dom.xi_axes[size_t(j)].back();
        X(i, j) = lo + u * (hi - lo);
      } else {
        T(i) = t_lo + u * (t_hi - t_lo);
      }
    }
  }
}

// Host data to a tensor of the run's dtype on the run's device.
torch::Tensor to_tensor(const Eigen::MatrixXd& m, const torch::TensorOptions& to) {
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r = m;
  return torch::from_blob(r.data(), {r.rows(), r.cols()}, torch::kFloat64).clone().to(to.device(), to.dtype().toScalarType());
}

torch::Tensor to_tensor(const std::vector<double>& v, const torch::TensorOptions& to) {
  return torch::tensor(v, torch::kFloat64).view({-1, 1}).to(to.device(), to.dtype().toScalarType());
}

double learning_rate(const TrainOptions& o, int64_t step) {
  if (o.lr_schedule == "constant" || o.adam_steps <= 1) return o.lr;
  double f = double(step) / double(o.adam_steps - 1);
  if (o.lr_schedule == "cosine") return o.lr_final + 0.5 * (o.lr - o.lr_final) * (1.0 + std::cos(M_PI * f));
  return o.lr * std::pow(o.lr_final / o.lr, f);  // exponential
}

torch::Tensor history_tensor(const std::vector<HistoryRow>& h) {
  auto t = torch::zeros({int64_t(h.size()), 7}, torch::kFloat64);
  auto a = t.accessor<double, 2>();
  for (size_t i = 0; i < h.size(); ++i) {
    a[int64_t(i)][0] = double(h[i].step);
    a[int64_t(i)][1] = h[i].phase;
    a[int64_t(i)][2] = h[i].lr;
    a[int64_t(i)][3] = h[i].loss;
    a[int64_t(i)][4] = h[i].pde;
    a[int64_t(i)][5] = h[i].data;
    a[int64_t(i)][6] = h[i].wall_s;
  }
  return t;
}

std::vector<HistoryRow> history_from(const torch::Tensor& t) {
  std::vector<HistoryRow> h(size_t(t.size(0)));
  auto a = t.accessor<double, 2>();
  for (size_t i = 0; i < h.size(); ++i) {
    h[i].step = int64_t(a[int64_t(i)][0]);
    h[i].phase = int(a[int64_t(i)][1]);
    h[i].lr = a[int64_t(i)][2];
    h[i].loss = a[int64_t(i)][3];
    h[i].pde = a[int64_t(i)][4];
    h[i].data = a[int64_t(i)][5];
    h[i].wall_s = a[int64_t(i)][6];
  }
  return h;
}

std::string sci(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3e", v);
  return b;
}

}  // namespace

bool on_lateral_face(const Domain& dom, const std::vector<double>& xi) {
  for (int i = 0; i < dom.k(); ++i) {
    const auto& ax = dom.xi_axes[size_t(i)];
    double scale = std::max(std::abs(ax.front()), std::abs(ax.back()));
    if (near(xi[size_t(i)], ax.front(), scale) || near(xi[size_t(i)], ax.back(), scale)) return true;
  }
  return false;
}

DataSelection select_training_rows(const Domain& dom, const sampling::Dataset& data, const TrainOptions& o) {
  DataSelection s;
  s.protocol = o.protocol;
  if (o.interior_t.size() == 2) {
    s.interior_lo = o.interior_t[0];
    s.interior_hi = o.interior_t[1];
  } else if (dom.model.problem == reduction::ProblemKind::value) {
    s.interior_lo = dom.T * 2.0 / 3.0;
    s.interior_hi = dom.T;
  } else {
    s.interior_lo = 0.0;
    s.interior_hi = dom.T / 2.0;
  }
  const bool lateral = o.protocol == "well_posed";
  s.is_training.assign(data.rows.size(), false);
  for (size_t r = 0; r < data.rows.size(); ++r) {
    const auto& row = data.rows[r];
    if (int(row.xi.size()) != dom.k())
      throw InputError(data.where(r) + ": expected " + std::to_string(dom.k()) + " features, got " +
                       std::to_string(row.xi.size()));
    bool face = on_lateral_face(dom, row.xi);
    bool in_t = row.t >= s.interior_lo - kTimeTol && row.t <= s.interior_hi + kTimeTol;
    if (in_t && o.exclude_test)
      for (double tt : dom.test_t)
        if (near(row.t, tt, dom.T)) in_t = false;
    if (lateral && face) {
      ++s.lateral;
    } else if (in_t) {
      ++s.interior;
    } else {
      continue;
    }
    s.rows.push_back(r);
    s.is_training[r] = true;
  }
  return s;
}

models::FieldOptions field_options(const Domain& dom, const TrainOptions& o, uint64_t seed) {
  models::FieldOptions f;
  f.k = dom.k();
  f.net.hidden = o.hidden;
  f.net.activation = o.activation;
  f.net.init = o.init;
  f.seed = seed;
  f.T = dom.T;
  f.output = models::output_transform_from_string(resolve_output(dom, o));
  if (o.normalize) {
    for (const auto& ax : dom.xi_axes) {
      f.lower.push_back(ax.front());
      f.upper.push_back(ax.back() > ax.front() ? ax.back() : ax.front() + 1.0);
    }
    auto [t_lo, t_hi] = pde_time_range(dom, o);
    f.lower.push_back(t_lo);
    f.upper.push_back(t_hi > t_lo ? t_hi : t_lo + 1.0);
  }
  const auto& spec = dom.model.cost.spec();
  if (f.output == models::OutputTransform::value_exp) {
    if (const systems::DecoderNet* dec = dom.model.cost.decoder()) {
      f.terminal = decoder_terminal(*dec);
    } else if (spec.kind == systems::CostSpec::Kind::quadratic) {
      f.terminal.kind = models::TerminalCost::Kind::quadratic;
      const auto& w = spec.terminal_weights.size() ? spec.terminal_weights : spec.weights;
      f.terminal.weights.assign(w.data(), w.data() + w.size());
    } else {
      f.terminal.kind = models::TerminalCost::Kind::min_affine;
      for (int j = 0; j < spec.C.rows(); ++j) {
        std::vector<double> row(size_t(spec.C.cols()));
        for (int i = 0; i < spec.C.cols(); ++i) row[size_t(i)] = spec.C(j, i);
        f.terminal.C.push_back(row);
      }
      f.terminal.d.assign(spec.d.data(), spec.d.data() + spec.d.size());
    }
  }
  return f;
}

models::TerminalCost decoder_terminal(const systems::DecoderNet& d) {
  models::TerminalCost t;
  t.kind = models::TerminalCost::Kind::mlp;
  t.mlp_activation = d.activation;
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  for (size_t l = 0; l < d.W.size(); ++l) {
    t.mlp_weights.push_back(matrix_to_tensor(d.W[l], f64));
    t.mlp_biases.push_back(matrix_to_tensor(d.b[l], f64).reshape({-1}));
  }
  const Eigen::VectorXd lo = d.clamp_lo(), hi = d.clamp_hi();
  t.mlp_lower.assign(lo.data(), lo.data() + lo.size());
  t.mlp_upper.assign(hi.data(), hi.data() + hi.size());
  return t;
}

void write_history_csv(const std::vector<HistoryRow>& h, const std::filesystem::path& path) {
  std::ostringstream s;
  s << "step,phase,lr,loss,pde,data,wall_s\n";
  s.precision(10);
  for (const auto& r : h)
    s << r.step << "," << (r.phase == 0 ? "adam" : "lbfgs") << "," << r.lr << "," << r.loss << "," << r.pde << ","
      << r.data << "," << r.wall_s << "\n";
  write_file_atomic(path, s.str());
}

TrainResult train(const Domain& dom, const sampling::Dataset& data, const TrainOptions& o, const RunContext& ctx,
                  const TrainControl& control) {
  Stopwatch clock;
  const int k = dom.k();
  if (k != dom.model.k())
    throw InputError("train: the grid has " + std::to_string(k) + " feature axes but the reduced model has " +
                     std::to_string(dom.model.k()) + " features");
  if (data.k != 0 && data.k != k)
    throw InputError("train: the dataset has k = " + std::to_string(data.k) + ", the problem k = " + std::to_string(k));
  if (data.problem != dom.model.problem)
    throw InputError(std::string("train: a ") + reduction::to_string(data.problem) + " dataset for a " +
                     reduction::to_string(dom.model.problem) + " problem");

  TrainResult res;
  auto& sum = res.summary;
  sum.seed = ctx.seed;
  sum.output = resolve_output(dom, o);
  sum.residual = resolve_residual(dom, o);
  sum.data_loss = resolve_data_loss(dom, o);
  sum.protocol = o.protocol;
  sum.dtype = o.dtype;
  sum.derivatives = o.derivatives;
  sum.adam_steps = o.adam_steps;
  sum.lbfgs_steps = o.lbfgs_steps;
  sum.ranks = ctx.world_size();

  res.selection = select_training_rows(dom, data, o);
  const auto& sel = res.selection;
  sum.n_data = int64_t(sel.rows.size());
  sum.n_data_interior = sel.interior;
  sum.n_data_lateral = sel.lateral;
  if (sel.rows.empty()) throw InputError("train: no dataset rows are selected as training data (train.interior_t)");

  const torch::Dtype dtype = o.dtype == "float64" ? torch::kFloat64 : torch::kFloat32;
  // Every tensor of the run is made with these options: the run's dtype on
  // the run's device (RunContext::device, validated by the CLI).
  const torch::TensorOptions dt = run_options(ctx, dtype);
  const bool value = dom.model.problem == reduction::ProblemKind::value;
  const auto scale = pde::residual_scale_from_string(sum.residual);
  if ((sum.data_loss == "relative" || sum.output == "value_exp") && sum.data_loss != "log_weighted")
    for (size_t r : sel.rows)
      if (!(data.rows[r].value > 0))
        throw InputError(data.where(r) + ": value phi = " + sci(data.rows[r].value) +
                         " must be > 0 for train.data_loss = relative / train.output = value_exp" +
                         (data.rows[r].log_value < -700
                              ? " (phi = exp(-V) underflows for V = " + sci(-data.rows[r].log_value) +
                                    "; train.data_loss = \"log_weighted\" fits V instead)"
                              : std::string()));
  if (sum.data_loss == "log_weighted")
    for (size_t r : sel.rows)
      if (!std::isfinite(data.rows[r].log_value) || !std::isfinite(data.rows[r].stderr_log))
        throw InputError(data.where(r) + ": V = -log phi is not finite (phi = " + sci(data.rows[r].value) +
                         "), which train.data_loss = \"log_weighted\" fits");
  models::PinnField field(field_options(dom, o, ctx.seed));
  const models::JetFunction jet_fn = models::jet_function(o.derivatives, field->net()->options(), k, ctx.log, dt.device());
  field->to(dt.device(), dtype);
  res.field = field;
  for (const auto& p : field->parameters()) sum.parameters += p.numel();

  pde::FeaturePde pde(dom.model);

  // Training data tensors.
  const int64_t nd = int64_t(sel.rows.size());
  Eigen::MatrixXd Xd(nd, k);
  std::vector<double> td, yd, wd;
  const bool log_space = sum.data_loss == "log_weighted";
  if (log_space && sum.output != "value_exp")
    throw InputError("train.data_loss: \"log_weighted\" fits V = -log phi and needs train.output = value_exp "
                     "(a value problem), got output " + sum.output);
  for (int64_t i = 0; i < nd; ++i) {
    const auto& row = data.rows[sel.rows[size_t(i)]];
    for (int j = 0; j < k; ++j) Xd(i, j) = row.xi[size_t(j)];
    td.push_back(row.t);
    if (log_space) {
      // V̄ = −log φ̄ and its delta-method standard error; the floor 1e-3 in V
      // is the relative floor 1e-3 in φ of the "weighted" loss.
      yd.push_back(-row.log_value);
      wd.push_back(1.0 / (row.stderr_log * row.stderr_log + 1e-6));
    } else {
      yd.push_back(row.value);
      double floor = 1e-3 * std::abs(row.value);
      wd.push_back(1.0 / (row.stderr_value * row.stderr_value + floor * floor + 1e-300));
    }
  }
  auto Xd_t = to_tensor(Xd, dt), td_t = to_tensor(td, dt), yd_t = to_tensor(yd, dt);
  // Inverse-variance weights scaled by κ = median (s²/ū²) (φ space) or
  // median s² (V space), so that the data loss at the noise level is the
  // typical squared relative error, as for "relative" (normalising by the
  // mean weight instead would hand all weight to the noise-free rows, e.g.
  // the terminal slice). The loss uses √w·(u − ū): w itself reaches 1e50 for
  // φ̄ ~ 1e-25 (the paper text's costs) and would overflow float32.
  {
    std::vector<double> rel;
    for (int64_t i = 0; i < nd; ++i) {
      const double y = log_space ? 1.0 : yd[size_t(i)];
      if (y != 0) rel.push_back(1.0 / (wd[size_t(i)] * y * y));
    }
    double kappa = 1.0;
    if (!rel.empty()) {
      std::nth_element(rel.begin(), rel.begin() + long(rel.size() / 2), rel.end());
      kappa = rel[rel.size() / 2];
    }
    for (auto& w : wd) w = std::sqrt(w * kappa);
  }
  if (dtype == torch::kFloat32 && sum.data_loss == "weighted")
    for (int64_t i = 0; i < nd; ++i)
      if ((yd[size_t(i)] != 0 && std::abs(yd[size_t(i)]) < 1e-30) || wd[size_t(i)] > 1e30) {
        std::ostringstream m;
        m << data.where(sel.rows[size_t(i)]) << " (t = " << td[size_t(i)] << "): value " << yd[size_t(i)]
          << " is below what a float32 " << sum.data_loss
          << " data loss can represent; use train.data_loss = log_weighted (fits V = -log phi) or "
             "train.dtype = float64";
        throw InputError("train.data_loss: " + m.str());
      }
  auto sw_t = to_tensor(wd, dt);
  auto inv_y = 1.0 / yd_t;

  // Data parallelism: rank r of N keeps the contiguous slice
  // [n·r/N, n·(r+1)/N) of the data rows and of each collocation set, sums its
  // squared residuals divided by the global counts, and the ranks add their
  // gradients (and loss terms) before every optimiser step: the sum is the
  // gradient of the full-batch loss, identical on every rank, so Adam and
  // L-BFGS (line searches included) take the same steps everywhere.
  parallel::Communicator* comm = ctx.world_size() > 1 ? ctx.comm : nullptr;
  const int64_t world = ctx.world_size(), rank = ctx.rank();
  auto slice_lo = [&](int64_t n) { return n * rank / world; };
  auto slice_n = [&](int64_t n) { return n * (rank + 1) / world - n * rank / world; };
  const int64_t d_lo = slice_lo(nd), nd_l = slice_n(nd);
  if (comm) {
    Xd_t = Xd_t.narrow(0, d_lo, nd_l);
    td_t = td_t.narrow(0, d_lo, nd_l);
    yd_t = yd_t.narrow(0, d_lo, nd_l);
    sw_t = sw_t.narrow(0, d_lo, nd_l);
    inv_y = inv_y.narrow(0, d_lo, nd_l);
  }
  pde::Coefficients c_anchor = pde.coefficients(Xd_t);

  // Collocation (plus anchors): points and their coefficients.
  torch::Tensor XP, tP;
  pde::Coefficients cP;
  int64_t epoch_loaded = -1;
  auto load_collocation = [&](int64_t epoch) {
    if (epoch == epoch_loaded) return;
    Eigen::MatrixXd Xc;
    Eigen::VectorXd Tc;
    collocation(dom, o, ctx.seed, epoch, Xc, Tc);
    auto Xc_t = to_tensor(Xc, dt);
    auto tc_t = torch::from_blob(Tc.data(), {Tc.size(), 1}, torch::kFloat64).clone().to(dt.device(), dtype);
    if (comm) {
      Xc_t = Xc_t.narrow(0, slice_lo(o.collocation), slice_n(o.collocation));
      tc_t = tc_t.narrow(0, slice_lo(o.collocation), slice_n(o.collocation));
    }
    auto cc = pde.coefficients(Xc_t);
    if (o.anchors) {
      XP = torch::cat({Xc_t, Xd_t});
      tP = torch::cat({tc_t, td_t});
      cP = {torch::cat({cc.alpha, c_anchor.alpha}), torch::cat({cc.drift, c_anchor.drift}),
            torch::cat({cc.r, c_anchor.r})};
    } else {
      XP = Xc_t, tP = tc_t, cP = cc;
    }
    epoch_loaded = epoch;
  };
  sum.n_collocation = o.collocation;
  const int64_t nc = comm ? slice_n(o.collocation) : o.collocation;  // this rank's collocation points
  const int64_t c_lo = comm ? slice_lo(o.collocation) : 0;
  // Global point counts: the denominators of the full-batch means.
  const double np_all = double(o.collocation + (o.anchors ? nd : 0)), nd_all = double(nd);

  struct Terms {
    double loss = 0, pde = 0, data = 0;
    torch::Tensor R, u, ud;  // residuals, field values and data predictions of the last evaluation
    int stop = 0;            // distributed: a signal seen by any rank at this evaluation (all agree)
  } last;
  auto loss_fn = [&]() -> torch::Tensor {
    auto j = pde.jet(field, XP, tP, jet_fn, cP);  // the generator L u as one stream of the fused jet
    auto R = pde.residual(j, cP, scale);
    auto Lp = comm ? R.pow(2).sum() / np_all : R.pow(2).mean();
    torch::Tensor ud = log_space ? (o.anchors ? j.g.narrow(0, nc, nd_l) : field->neg_log(Xd_t, td_t))
                                 : (o.anchors ? j.u.narrow(0, nc, nd_l) : field->forward(Xd_t, td_t));
    last.R = R.detach();
    last.u = j.u.detach();
    last.ud = ud.detach();
    torch::Tensor Ld;
    auto reduce_mean = [&](const torch::Tensor& e2) { return comm ? e2.sum() / nd_all : e2.mean(); };
    if (sum.data_loss == "relative")
      Ld = reduce_mean(((ud - yd_t) * inv_y).pow(2));
    else if (sum.data_loss == "weighted" || log_space)
      Ld = reduce_mean((sw_t * (ud - yd_t)).pow(2));
    else
      Ld = reduce_mean((ud - yd_t).pow(2));
    auto L = o.w_pde * Lp + o.w_data * Ld;
    if (comm) {  // the full-batch terms: this rank's partial sums plus the others'
      double terms[3] = {Lp.item<double>(), Ld.item<double>(), ctx.interrupted() ? 1.0 : 0.0};
      comm->allreduce_sum(terms, 3);
      last.pde = terms[0];
      last.data = terms[1];
      last.loss = o.w_pde * last.pde + o.w_data * last.data;
      last.stop = terms[2] > 0 ? (ctx.interrupted() ? ctx.interrupted() : SIGTERM) : 0;
      return L;
    }
    last.pde = Lp.item<double>();
    last.data = Ld.item<double>();
    last.loss = L.item<double>();
    return L;
  };
  (void)value;
  // Distributed: adds the ranks' gradients (one flat float64 buffer per step).
  auto sync_gradients = [&]() {
    if (!comm) return;
    std::vector<torch::Tensor> flat;
    for (auto& p : field->parameters())
      flat.push_back(p.grad().defined() ? p.grad().reshape({-1}).to(torch::kFloat64)
                                        : torch::zeros({p.numel()}, torch::kFloat64));
    auto buf = torch::cat(flat).to(torch::kCPU).contiguous();  // Gloo reduces host memory
    comm->allreduce_sum(buf.data_ptr<double>(), size_t(buf.numel()));
    int64_t off = 0;
    for (auto& p : field->parameters()) {
      auto g = buf.narrow(0, off, p.numel()).view(p.sizes()).to(p.device(), p.scalar_type());
      if (p.grad().defined())
        p.mutable_grad().copy_(g);
      else
        p.mutable_grad() = g;
      off += p.numel();
    }
  };

  const int64_t total = o.adam_steps + o.lbfgs_steps;
  int64_t step = 0;
  std::vector<HistoryRow>& hist = sum.history;

  FusedAdam adam(field->parameters(), torch::optim::AdamOptions(o.lr));  // Adam, one fused loop per tensor
  torch::optim::LBFGS lbfgs(field->parameters(), strong_wolfe_lbfgs(o.lbfgs_history).max_iter(o.lbfgs_chunk));

  const auto ckpt_path = control.dir.empty() ? std::filesystem::path() : control.dir / "checkpoint.pt";
  const auto prev_path = control.dir.empty() ? std::filesystem::path() : control.dir / "checkpoint.prev.pt";
  // A checkpoint is one self-verifying file (size + checksum, core/checked_file)
  // holding a LibTorch archive; the one before it is kept as checkpoint.prev.pt.
  int64_t saved_step = -1;
  auto save_checkpoint = [&]() {
    // Saving twice at one step would turn the previous checkpoint into a copy
    // of the latest (the state does not change between the two saves).
    if (ckpt_path.empty() || step == saved_step || !ctx.writes()) return;
    saved_step = step;
    torch::serialize::OutputArchive a, am, aa, al;
    field->save(am);
    adam.save(aa);
    // LBFGS keeps its `al` scratch vector pre-sized with undefined tensors,
    // which the archive cannot pickle; they are overwritten before each use,
    // so empty placeholders change nothing.
    for (auto& kv : lbfgs.state()) {
      auto& st = static_cast<torch::optim::LBFGSParamState&>(*kv.second);
      if (st.al()) {
        auto v = *st.al();
        for (auto& x : v)
          if (!x.defined()) x = torch::empty({0}, dt);
        st.al(v);
      }
    }
    lbfgs.save(al);
    a.write("model", am);
    a.write("adam", aa);
    a.write("lbfgs", al);
    a.write("step", torch::tensor({step}, torch::kInt64));
    a.write("history", history_tensor(hist));
    a.write("seed", torch::tensor({int64_t(ctx.seed)}, torch::kInt64));
    std::string payload;
    a.save_to([&](const void* buf, size_t n) -> size_t {
      payload.append(static_cast<const char*>(buf), n);
      return n;
    });
    write_checked_file(ckpt_path, payload, prev_path);
    write_history_csv(hist, control.dir / "loss_history.csv");
  };

  if (control.resume) {
    if (ckpt_path.empty()) throw InputError("--resume: no run directory to resume from");
    // The latest checkpoint, or the previous one when the latest is damaged
    // (a kill while it was written, a bad disk): never a corrupt one.
    std::vector<std::string> problems;
    bool loaded = false;
    for (const auto& path : {ckpt_path, prev_path}) {
      std::string why;
      auto payload = read_checked_file(path, &why);
      if (!payload) {
        problems.push_back(path.filename().string() + ": " + why);
        continue;
      }
      torch::Tensor st, h, sd;
      try {
        torch::serialize::InputArchive a, am, aa, al;
        a.load_from(payload->data(), payload->size());
        a.read("model", am);
        field->load(am);
        a.read("adam", aa);
        adam.load(aa);
        a.read("lbfgs", al);
        lbfgs.load(al);
        a.read("step", st);
        a.read("history", h);
        a.read("seed", sd);
      } catch (const c10::Error& e) {
        std::string w = e.what_without_backtrace();
        problems.push_back(path.filename().string() + ": does not match this configuration (" +
                           w.substr(0, w.find('\n')) + ")");
        continue;
      }
      if (uint64_t(sd.item<int64_t>()) != ctx.seed)
        throw InputError("--resume: " + path.string() + " was written with seed " + std::to_string(sd.item<int64_t>()) +
                         ", this run uses --seed " + std::to_string(ctx.seed));
      step = st.item<int64_t>();
      saved_step = step;
      hist = history_from(h);
      if (!problems.empty())
        *ctx.log << "train: note: " << problems.front() << "; resuming from " << path.filename().string()
                 << " (step " << step << ")\n";
      loaded = true;
      break;
    }
    if (!loaded) {
      std::string all;
      for (const auto& p : problems) all += (all.empty() ? "" : "; ") + p;
      throw InputError("--resume: no valid checkpoint in " + control.dir.string() + " (" + all + ")");
    }
    sum.resumed_from = step;
  }
  if (!control.dir.empty() && ctx.writes()) std::filesystem::create_directories(control.dir);

  const int64_t start_step = step;
  Progress progress("train", total, "steps", *ctx.log, 1.0, ctx.progress, start_step);
  // Where a non-finite loss comes from: the term, the first point whose
  // residual or prediction is not finite, and what at that point is not.
  auto point_of = [&](int64_t i) {
    std::ostringstream m;
    m.precision(6);
    auto X = XP[i].to(torch::kFloat64);
    m << "(xi = [";
    for (int j = 0; j < k; ++j) m << (j ? ", " : "") << X[j].item<double>();
    m << "], t = " << tP[i][0].item<double>() << ")";
    return m.str();
  };
  auto first_bad = [](const torch::Tensor& t) -> int64_t {
    auto bad = torch::logical_not(torch::isfinite(t.to(torch::kFloat64))).reshape({-1}).nonzero();
    return bad.numel() ? bad[0][0].item<int64_t>() : -1;
  };
  auto diagnose = [&](int64_t s, const char* phase) {
    std::ostringstream m;
    m << "train: non-finite loss at " << phase << " step " << s << " (loss " << sci(last.loss) << " = " << o.w_pde
      << " * pde " << sci(last.pde) << " + " << o.w_data << " * data " << sci(last.data) << ")";
    for (const auto& np : field->named_parameters())
      if (first_bad(np.value()) >= 0) {
        m << ": parameter " << np.key() << " is not finite: the previous update diverged (train.lr too large?)";
        return m.str();
      }
    if (!std::isfinite(last.pde) && last.R.defined()) {
      const int64_t i = first_bad(last.R);
      if (i >= 0) {
        m << ": the PDE residual is " << sci(last.R.reshape({-1})[i].item<double>()) << " at "
          << (i < nc ? "collocation point " + std::to_string(c_lo + i)
                     : data.where(sel.rows[size_t(d_lo + i - nc)]) + " (anchor)")
          << " " << point_of(i);
        const double u = last.u.reshape({-1})[i].item<double>();
        if (!std::isfinite(u)) m << "; the network's value there is " << sci(u);
        for (auto [name, c] : {std::pair<const char*, torch::Tensor>{"alpha", cP.alpha}, {"alpha*beta", cP.drift},
                               {"r", cP.r}})
          if (c.defined() && c.numel() > i && !std::isfinite(c.reshape({-1})[i].item<double>()))
            m << "; the coefficient " << name << "(xi) there is " << sci(c.reshape({-1})[i].item<double>());
      } else {
        m << ": every PDE residual is finite but the mean of their squares overflows (the residual is too large for "
          << o.dtype << ")";
      }
    } else if (!std::isfinite(last.data) && last.ud.defined()) {
      const int64_t i = first_bad(last.ud - yd_t);
      if (i >= 0)
        m << ": the data term is not finite at " << data.where(sel.rows[size_t(i)]) << " (prediction "
          << sci(last.ud.reshape({-1})[i].item<double>()) << ", data " << sci(yd[size_t(d_lo + i)]) << ")";
      else
        m << ": every data error is finite but their mean overflows";
    } else {
      m << ": both terms are finite; their weighted sum overflows (train.w_pde, train.w_data)";
    }
    m << (ckpt_path.empty() ? std::string() : "; last good checkpoint: " + ckpt_path.string());
    return m.str();
  };
  auto check_finite = [&](int64_t s, const char* phase) {
    if (!std::isfinite(last.loss)) throw RuntimeFailure(diagnose(s, phase));
  };
  // A finite loss can still have a non-finite gradient (e.g. an infinite
  // derivative); stop before it reaches the parameters and the checkpoint.
  auto check_gradients = [&](int64_t s, const char* phase) {
    for (const auto& np : field->named_parameters()) {
      const auto& g = np.value().grad();
      if (g.defined() && !std::isfinite(g.sum().item<double>()) && first_bad(g) >= 0)
        throw RuntimeFailure("train: non-finite gradient at " + std::string(phase) + " step " + std::to_string(s) +
                             " for parameter " + np.key() + " (loss " + sci(last.loss) + ", pde " + sci(last.pde) +
                             ", data " + sci(last.data) + ")" +
                             (ckpt_path.empty() ? std::string() : "; last good checkpoint: " + ckpt_path.string()));
    }
  };
  auto interrupt_now = [&](const char* phase) {
    // Distributed ranks stop at the same step: the one where any rank's
    // signal entered the loss terms' allreduce.
    if (const int sig = comm ? last.stop : ctx.interrupted()) {
      save_checkpoint();
      throw Interrupted(sig, "train: interrupted by " + signal_name(sig) + " during " + phase + " at step " +
                                 std::to_string(step) + " of " + std::to_string(total) + "; " +
                                 (ckpt_path.empty() ? std::string("nothing saved (no run directory)")
                                                    : "checkpoint saved: " + ckpt_path.string()));
    }
  };
  auto stop_now = [&]() { return control.stop_after >= 0 && step >= control.stop_after; };
  auto record = [&](int phase, double lr) {
    hist.push_back({step, phase, lr, last.loss, last.pde, last.data, clock.seconds()});
  };
  auto show = [&](double lr) {
    progress.update(step, "loss " + sci(last.loss) + " pde " + sci(last.pde) + " data " + sci(last.data) + " lr " +
                              sci(lr));
  };

  sum.termination = "completed";
  // ---- Adam
  while (step < o.adam_steps) {
    load_collocation(o.resample_every > 0 ? step / o.resample_every : 0);
    const double lr = learning_rate(o, step);
    for (auto& g : adam.param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
    adam.zero_grad();
    auto L = loss_fn();
    check_finite(step, "Adam");
    L.backward();
    sync_gradients();
    check_gradients(step, "Adam");
    adam.step();
    if (step % o.log_every == 0) record(0, lr);
    ++step;
    show(lr);
    if (o.checkpoint_every > 0 && step % o.checkpoint_every == 0) save_checkpoint();
    interrupt_now("Adam");
    if (stop_now()) {
      sum.termination = "stopped";
      break;
    }
  }
  // ---- L-BFGS on the last collocation set
  if (sum.termination == "completed" && o.lbfgs_steps > 0) {
    load_collocation(o.resample_every > 0 ? std::max<int64_t>(0, o.adam_steps - 1) / o.resample_every : 0);
    int64_t last_ckpt = step;
    while (step < total) {
      const int64_t iters = std::min<int64_t>(o.lbfgs_chunk, total - step);
      set_lbfgs_chunk(lbfgs, iters);
      lbfgs.step([&]() -> torch::Tensor {
        lbfgs.zero_grad();
        auto L = loss_fn();
        if (!std::isfinite(last.loss)) return comm ? torch::full({}, last.loss, L.options()) : L;  // reported after step() returns
        L.backward();
        if (!comm) return L;
        sync_gradients();
        return torch::full({}, last.loss, L.options());  // the full-batch loss, the same on every rank
      });
      check_finite(step, "L-BFGS");
      for (const auto& np : field->named_parameters())
        if (first_bad(np.value()) >= 0)
          throw RuntimeFailure("train: L-BFGS chunk ending at step " + std::to_string(step + iters) +
                               " made parameter " + np.key() + " non-finite" +
                               (ckpt_path.empty() ? std::string() : "; last good checkpoint: " + ckpt_path.string()));
      step += iters;
      record(1, 1.0);
      show(1.0);
      if (o.checkpoint_every > 0 && step - last_ckpt >= o.checkpoint_every) {
        save_checkpoint();
        last_ckpt = step;
      }
      interrupt_now("L-BFGS");
      if (stop_now()) {
        sum.termination = "stopped";
        break;
      }
    }
  }
  // Final loss terms at the final parameters (L-BFGS's last closure call may
  // have been a line-search trial point).
  {
    auto L = loss_fn();
    check_finite(step, "final");
    (void)L;
  }
  sum.steps_done = step;
  sum.final_loss = last.loss;
  sum.final_pde = last.pde;
  sum.final_data = last.data;
  sum.train_s = clock.seconds();
  sum.steps_per_s = sum.train_s > 0 ? double(step - start_step) / sum.train_s : 0.0;
  save_checkpoint();
  progress.finish("loss " + sci(last.loss) + " pde " + sci(last.pde) + " data " + sci(last.data));
  return res;
}

// ---------------------------------------------------------------- evaluation

namespace {

struct Accum {
  double abs = 0, pct = 0, vabs = 0, max = 0;
  int64_t n = 0;
  void add(double pred, double truth, bool value) {
    double e = std::abs(pred - truth);
    abs += e;
    pct += truth != 0 ? e / std::abs(truth) * 100.0 : 0.0;
    if (value && pred > 0 && truth > 0) vabs += std::abs(std::log(pred) - std::log(truth));
    max = std::max(max, e);
    ++n;
  }
  SliceError result(double t) const {
    SliceError s;
    s.t = t;
    s.points = n;
    if (n > 0) {
      s.abs_err = abs / double(n);
      s.pct_err = pct / double(n);
      s.v_abs_err = vabs / double(n);
      s.max_abs_err = max;
    }
    return s;
  }
};

}  // namespace

EvalSummary evaluate(models::PinnField& field, const Domain& dom, const Truth& truth, const DataSelection* trained,
                     const sampling::Dataset* data) {
  torch::NoGradGuard no_grad;
  const int k = dom.k();
  const bool value = dom.model.problem == reduction::ProblemKind::value;
  // Tensor grid of ξ (row-major over axes, last axis fastest).
  std::vector<std::vector<double>> pts(1);
  for (int i = 0; i < k; ++i) {
    std::vector<std::vector<double>> next;
    for (const auto& p : pts)
      for (double x : dom.xi_axes[size_t(i)]) {
        auto q = p;
        q.push_back(x);
        next.push_back(q);
      }
    pts.swap(next);
  }
  const int64_t np = int64_t(pts.size());
  Eigen::MatrixXd X(np, k);
  for (int64_t i = 0; i < np; ++i)
    for (int j = 0; j < k; ++j) X(i, j) = pts[size_t(i)][size_t(j)];
  const auto dt = field->parameters()[0].options();  // the field's dtype and device
  auto Xt = to_tensor(X, dt);

  // Training rows at (ξ, t), to separate seen from unseen test points.
  auto seen = [&](const std::vector<double>& xi, double t) {
    if (!trained || !data) return false;
    for (size_t r : trained->rows) {
      const auto& row = data->rows[r];
      if (!near(row.t, t, dom.T)) continue;
      bool same = true;
      for (int j = 0; j < k && same; ++j) same = near(row.xi[size_t(j)], xi[size_t(j)], 1.0 + std::abs(xi[size_t(j)]));
      if (same) return true;
    }
    return false;
  };
  auto is_test = [&](double t) {
    for (double tt : dom.test_t)
      if (near(t, tt, dom.T)) return true;
    return false;
  };

  EvalSummary ev;
  Accum test, unseen;
  for (double t : dom.t_axis) {
    auto tt = torch::full({np, 1}, t, dt);
    auto pred = field->forward(Xt, tt).to(torch::kCPU, torch::kFloat64).contiguous();
    const double* pp = pred.data_ptr<double>();
    Accum slice;
    const bool tst = is_test(t);
    for (int64_t i = 0; i < np; ++i) {
      double tr = truth(X.row(i).transpose(), t);
      slice.add(pp[i], tr, value);
      if (tst) {
        test.add(pp[i], tr, value);
        if (!seen(pts[size_t(i)], t)) unseen.add(pp[i], tr, value);
      }
    }
    ev.slices.push_back(slice.result(t));
  }
  // Test slices that are not on the grid's time axis.
  for (double t : dom.test_t) {
    bool on_axis = false;
    for (double ta : dom.t_axis) on_axis = on_axis || near(t, ta, dom.T);
    if (on_axis) continue;
    auto tt = torch::full({np, 1}, t, dt);
    auto pred = field->forward(Xt, tt).to(torch::kCPU, torch::kFloat64).contiguous();
    const double* pp = pred.data_ptr<double>();
    Accum slice;
    for (int64_t i = 0; i < np; ++i) {
      double tr = truth(X.row(i).transpose(), t);
      slice.add(pp[i], tr, value);
      test.add(pp[i], tr, value);
      unseen.add(pp[i], tr, value);
    }
    ev.slices.push_back(slice.result(t));
  }
  std::sort(ev.slices.begin(), ev.slices.end(), [](const SliceError& a, const SliceError& b) { return a.t < b.t; });
  ev.test = test.result(dom.test_t.empty() ? 0.0 : dom.test_t.front());
  ev.test_unseen = unseen.result(ev.test.t);
  return ev;
}

static nlohmann::json slice_json(const SliceError& s) {
  return {{"t", s.t},           {"points", s.points},   {"abs_err", s.abs_err},
          {"pct_err", s.pct_err}, {"v_abs_err", s.v_abs_err}, {"max_abs_err", s.max_abs_err}};
}

nlohmann::json to_json(const TrainSummary& s) {
  return {{"seed", s.seed},
          {"output", s.output},
          {"residual", s.residual},
          {"data_loss", s.data_loss},
          {"protocol", s.protocol},
          {"dtype", s.dtype},
          {"derivatives", s.derivatives},
          {"adam_steps", s.adam_steps},
          {"lbfgs_steps", s.lbfgs_steps},
          {"n_collocation", s.n_collocation},
          {"ranks", s.ranks},
          {"n_data", s.n_data},
          {"n_data_interior", s.n_data_interior},
          {"n_data_lateral", s.n_data_lateral},
          {"parameters", s.parameters},
          {"steps_done", s.steps_done},
          {"resumed_from", s.resumed_from},
          {"termination", s.termination},
          {"final_loss", s.final_loss},
          {"final_pde", s.final_pde},
          {"final_data", s.final_data},
          {"train_s", s.train_s},
          {"steps_per_s", s.steps_per_s}};
}

nlohmann::json metrics_json(const TrainSummary& s, const EvalSummary& e) {
  nlohmann::json j;
  j["test"] = slice_json(e.test);
  j["test_unseen"] = slice_json(e.test_unseen);
  j["slices"] = nlohmann::json::array();
  for (const auto& sl : e.slices) j["slices"].push_back(slice_json(sl));
  j["train_s"] = s.train_s;
  j["steps_per_s"] = s.steps_per_s;
  j["train"] = to_json(s);
  return j;
}

}  // namespace pirl::training
