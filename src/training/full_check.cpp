#include "training/full_check.hpp"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "core/error.hpp"
#include "core/rng.hpp"
#include "core/rng_streams.hpp"
#include "core/timer.hpp"
#include "sampling/sampler.hpp"

namespace pirl::training {

std::vector<Eigen::VectorXd> states_on_levels(const systems::FeatureMap& features,
                                              const std::vector<Eigen::VectorXd>& xi, double scale, uint64_t seed,
                                              uint64_t stream) {
  const int n = features.input_dim(), k = features.output_dim();
  std::vector<Eigen::VectorXd> out;
  out.reserve(xi.size());
  RandomStream rng(seed, stream);
  for (const auto& target : xi) {
    Eigen::VectorXd x = features.lift(target);
    for (int j = 0; j < n; ++j) x[j] += scale * rng.normal();
    // Gauss–Newton minimum-norm steps onto {p(x) = ξ}.
    for (int it = 0; it < 200; ++it) {
      torch::AutoGradMode on(true);
      at::Tensor X = torch::from_blob(x.data(), {1, n}, torch::kFloat64).clone().requires_grad_(true);
      at::Tensor P = features.forward(X);
      Eigen::VectorXd r(k);
      Eigen::MatrixXd J(k, n);
      for (int i = 0; i < k; ++i) {
        r[i] = P[0][i].item<double>() - target[i];
        at::Tensor g = torch::autograd::grad({P[0][i]}, {X}, {}, /*retain_graph=*/true, false, true)[0];
        if (!g.defined()) g = torch::zeros({1, n}, torch::kFloat64);
        g = g.contiguous();
        J.row(i) = Eigen::Map<const Eigen::VectorXd>(g.data_ptr<double>(), n).transpose();
      }
      if (r.norm() <= 1e-12 * (1.0 + target.norm())) break;
      const Eigen::MatrixXd JJt = J * J.transpose();
      x -= J.transpose() * JJt.ldlt().solve(r);
    }
    const Eigen::VectorXd p = features.value(x);
    if (!((p - target).norm() <= 1e-8 * (1.0 + target.norm())))
      throw RuntimeFailure("evaluate.full_check: no state found on the level set p(x) = xi (|p(x) - xi| = " +
                           std::to_string((p - target).norm()) + " after 200 Gauss-Newton steps)");
    out.push_back(x);
  }
  return out;
}

FullCheckSummary full_mc_check(models::PinnField& field, const systems::Sde& sde, const systems::FeatureMap& features,
                               const systems::FeatureCost& cost, const FullCheckOptions& o, const RunContext& ctx) {
  Stopwatch clock;
  FullCheckSummary s;
  s.states = o.states;
  s.paths = o.paths;
  const int k = features.output_dim();
  TORCH_CHECK(int(o.box.size()) == k, "full_mc_check: the box needs one interval per feature");
  const bool value = o.problem == reduction::ProblemKind::value;

  // ξ uniform in the box, then states on those level sets.
  std::vector<Eigen::VectorXd> xi(size_t(o.states), Eigen::VectorXd(k));
  RandomStream rng(ctx.seed, streams::kFullCheck);
  for (auto& v : xi)
    for (int i = 0; i < k; ++i) v[i] = o.box[size_t(i)].first + (o.box[size_t(i)].second - o.box[size_t(i)].first) * rng.uniform();
  const std::vector<Eigen::VectorXd> X = states_on_levels(features, xi, o.scale, ctx.seed, streams::kFullCheck + 1);

  sampling::SimulateOptions so = o.simulate;
  so.mode = sampling::SimulateMode::full;
  so.paths = o.paths;
  so.output = sampling::ValueColumn::phi;
  // The Brownian-bridge correction of full runs needs linear features;
  // otherwise survival is monitored at the Euler steps (bias O(√dt)).
  so.bridge = so.bridge && features.linear_weights() != nullptr;
  RunContext mc = ctx;
  mc.seed = ctx.seed ^ streams::kFullCheckSeed;
  const sampling::Dataset data =
      sampling::simulate_full(sde, features, cost, o.problem, o.T, X, o.times, so, mc, nullptr);

  // The field at (p(x), t) for every row, in one batch per time.
  torch::NoGradGuard ng;
  const auto opts = field->parameters().front().options();
  std::vector<double> rel_se;
  int64_t within = 0;
  for (const auto& r : data.rows) {
    FullCheckRow row;
    row.xi = Eigen::Map<const Eigen::VectorXd>(r.xi.data(), Eigen::Index(r.xi.size()));
    row.t = r.t;
    row.mc = r.value;
    row.se = r.stderr_value;
    s.rows.push_back(row);
  }
  if (!s.rows.empty()) {
    auto XI = torch::empty({int64_t(s.rows.size()), k}, torch::kFloat64);
    auto T = torch::empty({int64_t(s.rows.size()), 1}, torch::kFloat64);
    for (size_t q = 0; q < s.rows.size(); ++q) {
      for (int i = 0; i < k; ++i) XI[int64_t(q)][i] = s.rows[q].xi[i];
      T[int64_t(q)][0] = s.rows[q].t;
    }
    auto u = field->forward(XI.to(opts), T.to(opts)).to(torch::kCPU, torch::kFloat64).contiguous();
    for (size_t q = 0; q < s.rows.size(); ++q) s.rows[q].pinn = u.data_ptr<double>()[q];
  }
  for (auto& row : s.rows) {
    // A survival fraction of 0 or 1 has a zero sample SE; the Agresti–Coull
    // SE, sqrt(p~(1 − p~)/(N + 4)) with p~ = (N F + 2)/(N + 4), is the floor.
    if (!value) {
      const double N = double(o.paths), pt = (N * row.mc + 2.0) / (N + 4.0);
      row.se = std::max(row.se, std::sqrt(pt * (1.0 - pt) / (N + 4.0)));
    }
    const double a = std::abs(row.pinn - row.mc);
    s.abs_err += a;
    s.pct_err += std::abs(row.mc) > 0 ? a / std::abs(row.mc) * 100.0 : 0.0;
    within += a <= 3.0 * row.se ? 1 : 0;
    const double rse = value ? (std::abs(row.mc) > 0 ? row.se / std::abs(row.mc) : 0.0) : row.se;
    rel_se.push_back(rse);
    s.max_abs_se = std::max(s.max_abs_se, row.se);
  }
  if (!s.rows.empty()) {
    const double N = double(s.rows.size());
    s.abs_err /= N;
    s.pct_err /= N;
    s.within_3se = double(within) / N;
    std::sort(rel_se.begin(), rel_se.end());
    s.max_rel_se = rel_se.back();
    s.median_rel_se = rel_se[rel_se.size() / 2];
  }
  s.seed = mc.seed;
  s.wall_s = clock.seconds();
  return s;
}

}  // namespace pirl::training
