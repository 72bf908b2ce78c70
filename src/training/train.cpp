#include "training/train.hpp"

#include "systems/user_module.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/atomic_file.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "training/data.hpp"
#include "training/trainer.hpp"

namespace pirl::training {

namespace {

constexpr double kTimeTol = 1e-9;

bool near(double a, double b, double scale = 1.0) { return std::abs(a - b) <= kTimeTol * std::max(1.0, scale); }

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
  const bool lateral = o.protocol == Protocol::well_posed;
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
  f.output = resolve_output(dom, o);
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
    if (dom.model.cost.module_terminal()) {
      f.terminal.kind = models::TerminalCost::Kind::module;
      f.terminal.module = std::make_shared<torch::jit::Module>(dom.model.cost.module()->module());
    } else if (const systems::DecoderNet* dec = dom.model.cost.decoder()) {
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
  DataCheckReport checks = check_data(dom, data);
  enforce_data_checks(checks, o.strict_data, ctx, data.source);
  TrainResult res = PinnTrainer(dom, data, o, ctx, control).run();
  res.summary.data_checks = std::move(checks);
  return res;
}

double learning_rate(const TrainOptions& o, int64_t step) {
  if (o.lr_schedule == LrSchedule::constant || o.adam_steps <= 1) return o.lr;
  double f = double(step) / double(o.adam_steps - 1);
  if (o.lr_schedule == LrSchedule::cosine) return o.lr_final + 0.5 * (o.lr - o.lr_final) * (1.0 + std::cos(M_PI * f));
  return o.lr * std::pow(o.lr_final / o.lr, f);  // exponential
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

}  // namespace pirl::training
