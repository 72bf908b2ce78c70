// Parsers for the system, features, cost and reduction sections.
#include <cmath>
#include <filesystem>
#include <sstream>

#include <algorithm>
#include <limits>

#include <torch/torch.h>

#include "core/error.hpp"
#include "core/rng.hpp"
#include "io/config.hpp"
#include "systems/cost.hpp"
#include "systems/user_module.hpp"

namespace pirl::io {

using systems::CostSpec;
using systems::DiffusionSpec;
using systems::DriftSpec;
using systems::FeatureSpec;
using systems::MatrixSpec;

int feature_count(const FeatureSpec& f) {
  switch (f.kind) {
    case FeatureSpec::Kind::linear: return int(f.W.rows());
    case FeatureSpec::Kind::sum:
    case FeatureSpec::Kind::squared_norm: return int(f.ranges.size());
    case FeatureSpec::Kind::torchscript:
    case FeatureSpec::Kind::module: return f.k;
  }
  return 0;
}

static std::string shape(long r, long c) { return std::to_string(r) + "x" + std::to_string(c); }

static MatrixSpec parse_matrix_spec(ObjectReader r, int n) {
  MatrixSpec m;
  int forms = int(r.has("dense")) + int(r.has("sparse")) + int(r.has("banded"));
  if (forms != 1)
    throw_input(r.path(), "give exactly one of \"dense\", \"sparse\" or \"banded\"");
  if (r.has("dense")) {
    m.form = MatrixSpec::Form::dense;
    m.dense = as_matrix(r.raw("dense"), r.path_of("dense"), std::nullopt, std::nullopt);
    if (m.dense.rows() != n || m.dense.cols() != n)
      throw_input(r.path_of("dense"), "expected " + shape(n, n) + ", got " + shape(m.dense.rows(), m.dense.cols()));
    r.record("dense", r.raw("dense"));
  } else if (r.has("sparse")) {
    m.form = MatrixSpec::Form::sparse;
    m.rows = m.cols = n;
    const json& e = r.raw("sparse");
    std::string p = r.path_of("sparse");
    if (!e.is_array()) throw_input(p, "expected an array of [row, col, value] triplets, got " + show(e));
    for (size_t i = 0; i < e.size(); ++i) {
      std::string ip = p + "[" + std::to_string(i) + "]";
      if (!e[i].is_array() || e[i].size() != 3 || !e[i][0].is_number_integer() || !e[i][1].is_number_integer())
        throw_input(ip, "expected [row, col, value] with integer indices, got " + show(e[i]));
      long long a = e[i][0].get<long long>(), b = e[i][1].get<long long>();
      if (a < 0 || a >= n || b < 0 || b >= n)
        throw_input(ip, "index (" + std::to_string(a) + ", " + std::to_string(b) + ") is outside " + shape(n, n));
      m.triplets.emplace_back(int(a), int(b), as_number(e[i][2], ip + "[2]"));
    }
    r.record("sparse", e);
  } else {
    m.form = MatrixSpec::Form::banded_blocks;
    auto b = r.object("banded");
    m.blocks = int(b.integer_in("blocks", 1, 1, n));
    m.block_size = int(b.integer_in("block_size", n / m.blocks, 1, n));
    if ((long long)m.blocks * m.block_size != n)
      throw_input(b.path_of("block_size"), "blocks x block_size = " + std::to_string(m.blocks) + " x " +
                                               std::to_string(m.block_size) + " must equal system.dim = " +
                                               std::to_string(n));
    if (b.has("diagonal") && b.raw("diagonal").is_array()) {
      const Eigen::VectorXd d = b.vector("diagonal", m.blocks);  // one a_ii per block
      m.diagonal.assign(d.data(), d.data() + d.size());
    } else {
      m.diagonal.assign(size_t(m.blocks), b.number("diagonal", 0.0));  // one a_ii for every block
    }
    m.circulant = b.boolean("circulant", true);
    const json& bands = b.raw("bands");
    std::string bp = b.path_of("bands");
    if (!bands.is_array()) throw_input(bp, "expected an array of {\"offset\", \"value\"}, got " + show(bands));
    json rb = json::array();
    for (size_t i = 0; i < bands.size(); ++i) {
      json res;
      ObjectReader br(bands[i], bp + "[" + std::to_string(i) + "]", &res);
      systems::Band band;
      band.offset = int(br.integer("offset"));
      if (band.offset == 0 || std::abs(band.offset) >= m.block_size)
        throw_input(br.path_of("offset"), "expected a nonzero offset with |offset| < block_size " +
                                              std::to_string(m.block_size) + ", got " + std::to_string(band.offset));
      band.value = br.number("value");
      br.finish();
      m.bands.push_back(band);
      rb.push_back(res);
    }
    b.record("bands", rb);
    b.finish();
  }
  r.finish();
  return m;
}

static std::string resolve_config_file(ObjectReader& r, const std::string& key, const ExperimentConfig& cfg);

namespace {

// The problem module of the config, or an error at `where` saying it is needed.
std::shared_ptr<const systems::UserModule> need_module(const ExperimentConfig& cfg, const std::string& where) {
  if (cfg.module.empty())
    throw_input(where, "\"module\" needs the config's top-level \"module\": the TorchScript file of the problem "
                       "module (see docs/own_problem.md)");
  return systems::UserModule::open(cfg.module, "module");
}

// A fixed batch of N probe states (N×n), standard normal from the Philox stream of the probe.
at::Tensor probe_states(int N, int n) {
  RandomStream rng(0x9a0be, 0);
  std::vector<double> v(size_t(N) * size_t(n));
  for (auto& x : v) x = rng.normal();
  return torch::tensor(v, torch::kFloat64).view({N, n});
}

// ξ probes: each feature's grid minimum, midpoint and maximum.
at::Tensor probe_features(const ExperimentConfig& cfg, int k) {
  std::vector<double> v;
  for (int q = 0; q < 3; ++q)
    for (int i = 0; i < k; ++i) {
      const auto& g = cfg.grid.xi[size_t(i)];
      const double lo = *std::min_element(g.begin(), g.end()), hi = *std::max_element(g.begin(), g.end());
      v.push_back(q == 0 ? lo : q == 1 ? 0.5 * (lo + hi) : hi);
    }
  return torch::tensor(v, torch::kFloat64).view({3, k});
}

constexpr int kProbe = 4;

}  // namespace

void parse_module(ObjectReader& r, ExperimentConfig& cfg) {
  if (!r.has("module")) return;
  cfg.module = resolve_config_file(r, "module", cfg);
  systems::UserModule::open(cfg.module, r.path_of("module"));
}

void parse_system(ObjectReader& r, ExperimentConfig& cfg) {
  auto& s = cfg.system;
  s.dim = int(r.integer_in("dim", 0, 1, 10'000'000));
  const int n = s.dim;
  {
    auto d = r.object("drift");
    std::string type = d.choice("type", "linear", {"linear", "cubic", "module"});
    if (type == "module") {
      s.drift.kind = DriftSpec::Kind::module;
      s.drift.module = cfg.module;
      need_module(cfg, d.path_of("type"))
          ->probe("drift", probe_states(kProbe, n), {{kProbe, n}},
                  "([N, n], n = system.dim = " + std::to_string(n) + ")", "system.drift");
    } else if (type == "linear") {
      s.drift.kind = DriftSpec::Kind::linear;
      s.drift.A = parse_matrix_spec(d.object("A"), n);
    } else {
      s.drift.kind = DriftSpec::Kind::cubic;
      s.drift.theta = d.number("theta", 1.0);
    }
    d.finish();
  }
  if (r.has("sigma")) {
    auto g = r.object("sigma");
    int forms = int(g.has("scalar")) + int(g.has("diagonal")) + int(g.has("dense")) + int(g.has("type"));
    if (forms != 1)
      throw_input(g.path(), "give exactly one of \"scalar\", \"diagonal\", \"dense\" or \"type\": \"module\"");
    if (g.has("type")) {
      g.choice("type", {"module"});
      s.sigma.kind = DiffusionSpec::Kind::module;
      s.sigma.module = cfg.module;
      at::Tensor S = need_module(cfg, g.path_of("type"))
                         ->probe("sigma", probe_states(kProbe, n), {{kProbe, n, -1}, {kProbe, n}},
                                 "([N, n, m], or [N, n] for a diagonal sigma(x); n = system.dim = " +
                                     std::to_string(n) + ")",
                                 "system.sigma");
      s.sigma.diagonal_form = S.dim() == 2;
      s.sigma.cols = int(S.dim() == 2 ? n : S.size(2));
    } else if (g.has("scalar")) {
      s.sigma.kind = DiffusionSpec::Kind::scalar;
      s.sigma.scalar = g.number("scalar");
      if (s.sigma.scalar == 0) throw_input(g.path_of("scalar"), "sigma must be nonzero");
    } else if (g.has("diagonal")) {
      s.sigma.kind = DiffusionSpec::Kind::diagonal;
      s.sigma.diagonal = g.vector("diagonal", n);
    } else {
      s.sigma.kind = DiffusionSpec::Kind::dense;
      s.sigma.dense = g.matrix("dense");
      if (s.sigma.dense.rows() != n)
        throw_input(g.path_of("dense"), "expected " + std::to_string(n) + " rows (system.dim), got " +
                                            shape(s.sigma.dense.rows(), s.sigma.dense.cols()));
    }
    g.finish();
  } else {
    r.record("sigma", json{{"scalar", 1.0}});
  }
  if (auto nom = r.optional_object("nominal")) {
    if (s.sigma.kind == DiffusionSpec::Kind::module)
      throw_input(nom->path_of("K"), "linear nominal feedback needs a constant sigma");
    const int m = s.sigma.kind == DiffusionSpec::Kind::dense ? int(s.sigma.dense.cols()) : n;
    s.nominal.K = nom->matrix("K", m, n);
    if (s.drift.kind != DriftSpec::Kind::linear)
      throw_input(nom->path_of("K"), "linear nominal feedback needs a linear drift");
    nom->finish();
  }
}

// A file named by a config: a relative path is relative to the config file's
// folder. Returns the resolved path (the run may start from another folder)
// and records it.
static std::string resolve_config_file(ObjectReader& r, const std::string& key, const ExperimentConfig& cfg) {
  const std::string given = r.string(key);
  std::filesystem::path fp(given);
  if (fp.is_relative() && !cfg.source.empty()) fp = std::filesystem::path(cfg.source).parent_path() / fp;
  std::error_code ec;
  if (!std::filesystem::is_regular_file(fp, ec))
    throw_input(r.path_of(key), "cannot open file \"" + given + "\" (looked for " + fp.string() + ")");
  return fp.string();
}

void parse_features(ObjectReader& r, ExperimentConfig& cfg) {
  auto& f = cfg.features;
  const int n = cfg.system.dim;
  std::string type = r.choice("type", {"linear", "sum", "squared_norm", "torchscript", "module"});
  if (type == "module") {
    f.kind = FeatureSpec::Kind::module;
    f.path = cfg.module;
    at::Tensor P = need_module(cfg, r.path_of("type"))
                       ->probe("features", probe_states(kProbe, n), {{kProbe, -1}},
                               "([N, k], one column per feature)", "features");
    f.k = int(P.size(1));
    if (f.k < 1) throw_input("features", "features(x) of \"" + cfg.module + "\" returns no features");
    f.bounds.assign(size_t(f.k), {-std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()});
    if (r.has("range")) {
      // One [lower, upper] per feature (null: unbounded): the features' natural range.
      const json& g = r.raw("range");
      const std::string p = r.path_of("range");
      if (!g.is_array() || int(g.size()) != f.k)
        throw_input(p, "expected " + std::to_string(f.k) + " [lower, upper] pairs (one per feature; null: unbounded), got " + show(g));
      for (int i = 0; i < f.k; ++i) {
        const std::string ip = p + "[" + std::to_string(i) + "]";
        if (!g[size_t(i)].is_array() || g[size_t(i)].size() != 2)
          throw_input(ip, "expected [lower, upper] (null: unbounded), got " + show(g[size_t(i)]));
        auto& b = f.bounds[size_t(i)];
        if (!g[size_t(i)][0].is_null()) b.first = as_number(g[size_t(i)][0], ip + "[0]");
        if (!g[size_t(i)][1].is_null()) b.second = as_number(g[size_t(i)][1], ip + "[1]");
        if (!(b.first < b.second)) throw_input(ip, "expected lower < upper, got " + show(g[size_t(i)]));
        const at::Tensor col = P.select(1, i);
        if ((col < b.first).any().item<bool>() || (col > b.second).any().item<bool>())
          throw_input(ip, "features(x) of \"" + cfg.module + "\" leaves this range on the probe states");
      }
      r.record("range", g);
    }
  } else if (type == "linear") {
    f.kind = FeatureSpec::Kind::linear;
    f.W = r.matrix("W");
    if (f.W.cols() != n)
      throw_input(r.path_of("W"), "expected " + std::to_string(n) + " columns (system.dim), got " +
                                      shape(f.W.rows(), f.W.cols()));
    Eigen::FullPivLU<Eigen::MatrixXd> lu(f.W * f.W.transpose());
    if (!lu.isInvertible()) throw_input(r.path_of("W"), "rows must be linearly independent");
  } else if (type == "sum" || type == "squared_norm") {
    f.kind = type == "sum" ? FeatureSpec::Kind::sum : FeatureSpec::Kind::squared_norm;
    const json& rg = r.raw("ranges");
    std::string p = r.path_of("ranges");
    if (!rg.is_array() || rg.empty())
      throw_input(p, "expected an array of inclusive index ranges [first, last], got " + show(rg));
    std::vector<bool> used(size_t(n), false);
    for (size_t i = 0; i < rg.size(); ++i) {
      std::string ip = p + "[" + std::to_string(i) + "]";
      if (!rg[i].is_array() || rg[i].size() != 2 || !rg[i][0].is_number_integer() || !rg[i][1].is_number_integer())
        throw_input(ip, "expected [first, last] (0-based, inclusive), got " + show(rg[i]));
      long long a = rg[i][0].get<long long>(), b = rg[i][1].get<long long>();
      if (a < 0 || b >= n || a > b)
        throw_input(ip, "range " + show(rg[i]) + " is not within [0, " + std::to_string(n - 1) + "] or is empty");
      for (long long j = a; j <= b; ++j) {
        if (used[size_t(j)]) throw_input(ip, "ranges overlap at index " + std::to_string(j));
        used[size_t(j)] = true;
      }
      f.ranges.emplace_back(int(a), int(b));
    }
    r.record("ranges", rg);
  } else {
    f.kind = FeatureSpec::Kind::torchscript;
    f.path = resolve_config_file(r, "path", cfg);
    f.k = int(r.integer_in("k", 1, 1, 64));
  }
}

void parse_cost(ObjectReader& r, ExperimentConfig& cfg) {
  auto& c = cfg.cost;
  const int k = feature_count(cfg.features);
  bool safety = cfg.problem.kind == reduction::ProblemKind::safety;
  std::string type =
      r.choice("type", safety ? "min_affine" : "quadratic", {"quadratic", "min_affine", "decoder", "module"});
  if (type == "module") {
    c.kind = CostSpec::Kind::module;
    c.module = cfg.module;
    c.k = k;
    auto m = need_module(cfg, r.path_of("type"));
    const at::Tensor XI = probe_features(cfg, k);
    const std::vector<std::vector<long>> shapes = {{XI.size(0)}, {XI.size(0), 1}};
    const std::string expect = "([N], one value per state; xi is [N, k], k = " + std::to_string(k) + ")";
    if (safety) {
      c.running_method = "barrier";
      m->probe("barrier", XI, shapes, expect, "cost");
    } else {
      c.running_method = "running_cost";
      c.terminal_module = true;
      m->probe("running_cost", XI, shapes, expect, "cost");
      m->probe("terminal_cost", XI, shapes, expect, "cost");
    }
  } else if (type == "decoder") {
    if (safety)
      throw_input(r.path_of("type"), "a learned decoder cost serves value problems; a safety problem needs a "
                                     "\"min_affine\" barrier");
    c.kind = CostSpec::Kind::decoder;
    c.path = resolve_config_file(r, "path", cfg);
    systems::DecoderNet::load(c.path, k, r.path_of("path"));  // validated here, where the input enters
  } else if (type == "quadratic") {
    if (safety)
      throw_input(r.path_of("type"), "a safety problem needs a barrier: use \"min_affine\"");
    c.kind = CostSpec::Kind::quadratic;
    c.weights = r.vector("weights", k);
    if (r.has("terminal_weights")) {
      c.terminal_weights = r.vector("terminal_weights", k);
    } else {
      c.terminal_weights = c.weights;
      r.record("terminal_weights", std::vector<double>(c.weights.data(), c.weights.data() + k));
    }
    for (int i = 0; i < k; ++i)
      if (c.weights[i] < 0 || c.terminal_weights[i] < 0)
        throw_input(r.path_of("weights"), "weights must be >= 0 (a cost bounded below)");
  } else {
    c.kind = CostSpec::Kind::min_affine;
    if (!r.has("C"))
      throw_input(r.path_of("C"), r.missing("C") +
                                      (safety ? ": a safety problem needs a barrier r(xi) = min_j (C_j xi + d_j), "
                                                "safe where r >= 0; give cost.C (one row per piece) and cost.d"
                                              : ""));
    c.C = r.matrix("C", std::nullopt, k);
    c.d = r.vector("d", int(c.C.rows()));
  }
}

void parse_reduction(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.reduction;
  o.method = r.choice("method", reduction::ReductionOptions::Method::automatic);
  if (o.method == reduction::ReductionOptions::Method::closed_form && cfg.features.kind != FeatureSpec::Kind::linear &&
      cfg.features.kind != FeatureSpec::Kind::sum)
    throw_input(r.path_of("method"), "\"closed_form\" needs linear features");
  o.samples_per_level = int(r.integer_in("samples_per_level", o.samples_per_level, 2, 1 << 20));
  o.sample_scale = r.positive("sample_scale", o.sample_scale);
  o.tolerance = r.positive("tolerance", o.tolerance);
  o.fit_tolerance = r.positive("fit_tolerance", o.fit_tolerance);
  o.fit = r.choice("fit", o.fit);
  o.projection_iters = int(r.integer_in("projection_iters", o.projection_iters, 1, 10000));
  o.allow_inexact = r.boolean("allow_inexact", false);
  o.chebyshev_points = int(r.integer_in("chebyshev_points", o.chebyshev_points, 2, 1024));
  o.chebyshev_extend = r.nonnegative("chebyshev_extend", o.chebyshev_extend);
}

}  // namespace pirl::io
