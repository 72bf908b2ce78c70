#include "io/reduced_model_json.hpp"

#include <cmath>

#include "core/error.hpp"
#include "io/json_reader.hpp"

namespace pirl::io {

using reduction::Fit1D;
using nlohmann::json;

static const char* kind_name(Fit1D::Kind k) {
  switch (k) {
    case Fit1D::Kind::constant: return "constant";
    case Fit1D::Kind::affine: return "affine";
    case Fit1D::Kind::table: return "table";
    case Fit1D::Kind::chebyshev: return "chebyshev";
  }
  return "?";
}

json to_json(const Fit1D& f) {
  json j = {{"kind", kind_name(f.kind)}};
  switch (f.kind) {
    case Fit1D::Kind::constant: j["value"] = f.value; break;
    case Fit1D::Kind::affine:
      j["slope"] = f.slope;
      j["intercept"] = f.intercept;
      break;
    case Fit1D::Kind::table:
      j["grid"] = f.grid;
      j["values"] = f.values;
      break;
    case Fit1D::Kind::chebyshev:
      j["interval"] = f.grid;
      j["coefficients"] = f.values;
      break;
  }
  j["spread"] = f.spread;
  j["residual"] = f.residual;
  return j;
}

static std::vector<double> vec(const Eigen::VectorXd& v) { return {v.data(), v.data() + v.size()}; }

json to_json(const systems::CostSpec& c) {
  if (c.kind == systems::CostSpec::Kind::quadratic)
    return {{"type", "quadratic"}, {"weights", vec(c.weights)}, {"terminal_weights", vec(c.terminal_weights)}};
  if (c.kind == systems::CostSpec::Kind::decoder) return {{"type", "decoder"}, {"path", c.path}};
  if (c.kind == systems::CostSpec::Kind::module)
    return {{"type", "module"}, {"module", c.module}, {"running", c.running_method},
            {"terminal", c.terminal_module ? "terminal_cost" : "none"}};
  json C = json::array();
  for (int i = 0; i < c.C.rows(); ++i) C.push_back(vec(c.C.row(i).transpose()));
  return {{"type", "min_affine"}, {"C", C}, {"d", vec(c.d)}};
}

json to_json(const reduction::ReducedModel& m) {
  json f = json::array();
  for (const auto& rf : m.features) {
    json e = {{"alpha", to_json(rf.alpha)}, {"drift", to_json(rf.drift)}};
    if (std::isfinite(rf.lower) || std::isfinite(rf.upper))
      e["range"] = {std::isfinite(rf.lower) ? json(rf.lower) : json(nullptr), std::isfinite(rf.upper) ? json(rf.upper) : json(nullptr)};
    f.push_back(e);
  }
  return {{"problem", reduction::to_string(m.problem)},
          {"k", m.k()},
          {"exact", m.exact},
          {"cross_diffusion", m.cross_diffusion},
          {"features", f},
          {"cost", to_json(m.cost.spec())}};
}

json to_json(const reduction::ReductionSummary& s) {
  json j = to_json(s.model);
  for (size_t i = 0; i < s.features.size(); ++i) {
    const auto& r = s.features[i];
    json levels = json::array();
    for (const auto& l : r.levels)
      levels.push_back({{"xi", l.xi},
                        {"a_min", l.a_min},
                        {"a_max", l.a_max},
                        {"drift_min", l.drift_min},
                        {"drift_max", l.drift_max},
                        {"projection_err", l.projection_err}});
    j["features"][i]["levels"] = levels;
    j["features"][i]["spread_a"] = r.spread_a;
    j["features"][i]["spread_drift"] = r.spread_drift;
    j["features"][i]["min_a"] = r.min_a;
    if (r.closed_form) j["features"][i]["closed_form_residual"] = r.closed_form_residual;
  }
  j["method"] = s.method;
  j["tolerance"] = s.tolerance;
  j["states_sampled"] = s.states_sampled;
  j["seed"] = s.seed;
  j["wall_s"] = s.wall_s;
  j["notes"] = s.notes;
  return j;
}

Fit1D fit_from_json(const json& j, const std::string& path) {
  json ignore;
  ObjectReader r(j, path, &ignore);
  std::string kind = r.choice("kind", {"constant", "affine", "table", "chebyshev"});
  Fit1D f;
  if (kind == "chebyshev") {
    f.kind = Fit1D::Kind::chebyshev;
    f.grid = r.numbers("interval");
    f.values = r.numbers("coefficients");
    if (f.grid.size() != 2 || !(f.grid[1] > f.grid[0]))
      throw_input(r.path_of("interval"), "expected [lo, hi] with lo < hi");
    if (f.values.empty()) throw_input(r.path_of("coefficients"), "expected at least one coefficient");
  } else if (kind == "constant") {
    f = Fit1D::constant_fit(r.number("value"));
  } else if (kind == "affine") {
    f = Fit1D::affine_fit(r.number("slope"), r.number("intercept"));
  } else {
    f.kind = Fit1D::Kind::table;
    f.grid = r.numbers("grid");
    f.values = r.numbers("values");
    if (f.grid.empty() || f.grid.size() != f.values.size())
      throw_input(r.path_of("values"), "grid and values must be non-empty and of equal length");
    for (size_t i = 1; i < f.grid.size(); ++i)
      if (!(f.grid[i] > f.grid[i - 1])) throw_input(r.path_of("grid"), "grid must be strictly increasing");
  }
  f.spread = r.nonnegative("spread", 0.0);
  f.residual = r.nonnegative("residual", 0.0);
  // Per-level diagnostics written by `pirl reduce` are informational.
  (void)r.has("levels");
  return f;
}

reduction::ReducedModel reduced_model_from_json(const json& j, const std::string& path) {
  if (!j.is_object()) throw_input(path, "expected a reduced-model object, got " + show(j));
  reduction::ReducedModel m;
  std::string problem = j.value("problem", "value");
  if (problem != "value" && problem != "safety") throw_input(path + ".problem", "expected \"value\" or \"safety\"");
  m.problem = problem == "value" ? reduction::ProblemKind::value : reduction::ProblemKind::safety;
  m.exact = j.value("exact", false);
  m.cross_diffusion = j.value("cross_diffusion", 0.0);
  if (!j.contains("features") || !j["features"].is_array() || j["features"].empty())
    throw_input(path + ".features", "expected a non-empty array");
  for (size_t i = 0; i < j["features"].size(); ++i) {
    std::string fp = path + ".features[" + std::to_string(i) + "]";
    const json& f = j["features"][i];
    if (!f.is_object() || !f.contains("alpha") || !f.contains("drift"))
      throw_input(fp, "expected {\"alpha\": ..., \"drift\": ...}");
    reduction::ReducedFeature rf;
    rf.alpha = fit_from_json(f["alpha"], fp + ".alpha");
    rf.drift = fit_from_json(f["drift"], fp + ".drift");
    if (f.contains("range")) {
      const json& g = f["range"];
      if (!g.is_array() || g.size() != 2) throw_input(fp + ".range", "expected [lower, upper] (null: unbounded)");
      if (!g[0].is_null()) rf.lower = as_number(g[0], fp + ".range[0]");
      if (!g[1].is_null()) rf.upper = as_number(g[1], fp + ".range[1]");
    }
    m.features.push_back(rf);
  }
  return m;
}

}  // namespace pirl::io
