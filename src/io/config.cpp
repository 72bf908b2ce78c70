#include "io/config.hpp"
#include "io/device_spelling.hpp"

#include <cmath>
#include <sstream>

#include "core/device.hpp"
#include "core/error.hpp"
#include "core/grid.hpp"

namespace pirl::io {

std::vector<double> parse_axis(ObjectReader r) {
  std::vector<double> v;
  if (r.has("values")) {
    v = r.numbers("values");
    if (v.empty()) throw_input(r.path_of("values"), "expected at least one value");
    for (size_t i = 1; i < v.size(); ++i)
      if (!(v[i] > v[i - 1]))
        throw_input(r.path_of("values"), "values must be strictly increasing (entry " +
                                             std::to_string(i) + " is " + show(v[i]) + ")");
  } else {
    double lo = r.number("min"), hi = r.number("max");
    double step = r.positive("step");
    if (hi < lo) throw_input(r.path_of("max"), "max " + show(hi) + " is below min " + show(lo));
    if ((hi - lo) / step > 1e6) throw_input(r.path_of("step"), "more than 1e6 grid points");
    v = make_axis(lo, hi, step);
  }
  r.finish();
  return v;
}

static void parse_grid(ObjectReader r, ExperimentConfig& cfg) {
  const json& xi = r.raw("xi");
  if (!xi.is_array() || xi.empty())
    throw_input(r.path_of("xi"), "expected an array with one axis per feature, got " + show(xi));
  json resolved_axes = json::array();
  for (size_t i = 0; i < xi.size(); ++i) {
    json res;
    cfg.grid.xi.push_back(parse_axis(ObjectReader(xi[i], r.path_of("xi") + "[" + std::to_string(i) + "]", &res)));
    resolved_axes.push_back(res);
  }
  r.record("xi", resolved_axes);
  const int kf = feature_count(cfg.features);
  if (int(cfg.grid.xi.size()) != kf)
    throw_input(r.path_of("xi"), "expected " + std::to_string(kf) + " axes (one per feature), got " +
                                     std::to_string(cfg.grid.xi.size()));
  if (cfg.features.kind == systems::FeatureSpec::Kind::squared_norm)
    for (size_t i = 0; i < cfg.grid.xi.size(); ++i)
      if (cfg.grid.xi[i].front() <= 0)
        throw_input(r.path_of("xi") + "[" + std::to_string(i) + "]",
                    "grid value " + show(cfg.grid.xi[i].front()) +
                        " is outside the feature's range (0, inf) of a squared norm");
  cfg.grid.t = parse_axis(r.object("t"));
  const auto& t = cfg.grid.t;
  cfg.grid.dt = t.size() > 1 ? t[1] - t[0] : cfg.problem.T;
  for (size_t i = 1; i < t.size(); ++i)
    if (std::abs((t[i] - t[i - 1]) - cfg.grid.dt) > 1e-9 * std::max(1.0, cfg.grid.dt))
      throw_input(r.path_of("t"), "the time grid must be uniform");
  if (t.front() < -1e-12 || t.back() > cfg.problem.T + 1e-9) {
    std::ostringstream s;
    s << "times must lie in [0, problem.T = " << cfg.problem.T << "], got [" << t.front() << ", "
      << t.back() << "]";
    throw_input(r.path_of("t"), s.str());
  }
  r.finish();
}

void parse_required_section(ObjectReader& r, const std::string& key, void (*fn)(ObjectReader&, ExperimentConfig&),
                            ExperimentConfig& cfg) {
  auto s = r.object(key);
  fn(s, cfg);
  s.finish();
}

ExperimentConfig parse_config(const json& root, const std::string& source) {
  ExperimentConfig cfg;
  cfg.source = source;
  json resolved = json::object();
  ObjectReader r(root, "", &resolved);
  cfg.name = r.string("name", "experiment");
  cfg.device = r.string("device", "cpu");
  if (!is_device_spelling(cfg.device))
    throw_input(r.path_of("device"), "expected \"cpu\", \"cuda\" or \"cuda:<index>\", got \"" + cfg.device + "\"");
  {
    auto p = r.object("problem");
    std::string kind = p.choice("type", {"value", "safety"});
    cfg.problem.kind = kind == "value" ? reduction::ProblemKind::value : reduction::ProblemKind::safety;
    cfg.problem.T = p.positive("T");
    p.finish();
  }
  parse_module(r, cfg);
  parse_required_section(r, "system", parse_system, cfg);
  parse_required_section(r, "features", parse_features, cfg);
  {
    auto g = r.object("grid");
    parse_grid(std::move(g), cfg);
  }
  {
    if (!r.has("cost") && cfg.problem.kind == reduction::ProblemKind::safety)
      throw_input("cost", "required key is missing: a safety problem needs a barrier, e.g. "
                          "{\"type\": \"min_affine\", \"C\": [[-1, 0]], \"d\": [4]}");
    auto c = r.object("cost");
    parse_cost(c, cfg);
    c.finish();
  }
  auto section = [&](const char* key, void (*fn)(ObjectReader&, ExperimentConfig&)) {
    static const json empty = json::object();
    json* sub = &resolved[key];
    ObjectReader s = r.has(key) ? r.object(key) : ObjectReader(empty, key, sub);
    fn(s, cfg);
    s.finish();
  };
  section("reduction", parse_reduction);
  section("simulate", parse_simulate);
  section("reference", parse_reference);
  section("train", parse_train);
  section("control", parse_control);
  section("evaluate", parse_evaluate);
  section("autoencoder", parse_autoencoder);  // after evaluate: its pipeline needs the test slices
  r.finish();
  cfg.resolved = resolved;
  return cfg;
}

}  // namespace pirl::io
