// Parser for the `control` section (closed-loop evaluation, refinement).
#include <cmath>
#include <set>

#include "core/error.hpp"
#include "io/config.hpp"

namespace pirl::io {

namespace {

// Rows of exactly `dim` numbers; the message names the row and the rule.
std::vector<Eigen::VectorXd> vectors(ObjectReader& r, const std::string& key, int dim, const std::string& what) {
  std::vector<Eigen::VectorXd> out;
  if (!r.has(key)) {
    r.record(key, json::array());
    return out;
  }
  const json& v = r.raw(key);
  if (!v.is_array()) throw_input(r.path_of(key), "expected an array of rows, got " + show(v));
  for (size_t i = 0; i < v.size(); ++i) {
    const std::string p = r.path_of(key) + "[" + std::to_string(i) + "]";
    if (!v[i].is_array()) throw_input(p, "expected an array of " + std::to_string(dim) + " numbers, got " + show(v[i]));
    if (int(v[i].size()) != dim)
      throw_input(p, "expected " + std::to_string(dim) + " entries (" + what + "), got " + std::to_string(v[i].size()));
    Eigen::VectorXd x(dim);
    for (int j = 0; j < dim; ++j) x[j] = as_number(v[i][size_t(j)], p + "[" + std::to_string(j) + "]");
    out.push_back(x);
  }
  r.record(key, v);
  return out;
}

std::vector<int64_t> increasing_counts(ObjectReader& r, const std::string& key, const std::vector<int64_t>& def) {
  auto v = r.integers(key, std::vector<long long>(def.begin(), def.end()));
  if (v.empty()) throw_input(r.path_of(key), "expected at least one rollout count");
  for (size_t i = 0; i < v.size(); ++i) {
    const std::string p = r.path_of(key) + "[" + std::to_string(i) + "]";
    if (v[i] < 2 || v[i] > (1LL << 32)) throw_input(p, "expected a count in [2, 2^32], got " + std::to_string(v[i]));
    if (i && v[i] <= v[i - 1]) throw_input(p, "counts must be strictly increasing, got " + std::to_string(v[i]) +
                                                  " after " + std::to_string(v[i - 1]));
  }
  return std::vector<int64_t>(v.begin(), v.end());
}

bool whole_multiple(double span, double dt) {
  const double q = span / dt;
  return std::round(q) >= 1 && std::abs(q - std::round(q)) <= 1e-6 * std::max(1.0, q);
}

}  // namespace

std::string value_model_file(const std::string& spelling) { return spelling == "train" ? std::string() : spelling; }

void parse_control(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.control;
  const double T = cfg.problem.T;
  o.initial_states = vectors(r, "initial_states", cfg.n(), "system.dim");
  o.initial_features = vectors(r, "initial_features", cfg.k(), "one per feature");
  o.rollouts = r.integer_in("rollouts", o.rollouts, 2, 1LL << 32);
  o.horizon = r.positive("horizon", T);
  if (o.horizon > T * (1 + 1e-12))
    throw_input(r.path_of("horizon"), "horizon " + show(o.horizon) + " exceeds problem.T = " + show(T));
  o.dt = r.positive("dt", std::min(o.dt, o.horizon));
  if (!whole_multiple(o.horizon, o.dt))
    throw_input(r.path_of("dt"), "dt = " + show(o.dt) + " does not divide the horizon " + show(o.horizon));
  o.block = r.integer_in("block", o.block, 1, 1 << 20);
  if ((o.rollouts + o.block - 1) / o.block > 0xFFFF)
    throw_input(r.path_of("block"), "more than 65535 blocks of rollouts per state; raise the block size");
  const std::string model = r.string("model", o.model_file.empty() ? std::string("train") : o.model_file);
  if (model.empty()) throw_input(r.path_of("model"), "expected \"train\" or the path of a model.pt, got \"\"");
  o.model_file = value_model_file(model);
  {
    std::vector<control::ControllerKind> kinds;
    if (r.has("controllers")) {
      const json& v = r.raw("controllers");
      if (!v.is_array() || v.empty())
        throw_input(r.path_of("controllers"), "expected a non-empty array of \"pinn\", \"optimal\", \"zero\", got " + show(v));
      std::set<std::string> seen;
      for (size_t i = 0; i < v.size(); ++i) {
        const std::string p = r.path_of("controllers") + "[" + std::to_string(i) + "]";
        const auto kind = v[i].is_string() ? parse_enum<control::ControllerKind>(v[i].get<std::string>()) : std::nullopt;
        if (!kind) throw_input(p, "expected \"pinn\", \"optimal\" or \"zero\", got " + show(v[i]));
        if (!seen.insert(v[i].get<std::string>()).second) throw_input(p, "listed twice: " + show(v[i]));
        kinds.push_back(*kind);
      }
    } else {
      kinds = o.controllers;
    }
    r.record("controllers", json(enum_name_list(kinds)));
    o.controllers = kinds;
  }
  o.keep_paths = r.integer_in("keep_paths", o.keep_paths, 0, 1000);
  o.histogram_bins = r.integer_in("histogram_bins", o.histogram_bins, 5, 10000);

  static const json empty = json::object();
  json sub_resolved;
  ObjectReader f = r.has("refine") ? r.object("refine") : ObjectReader(empty, r.path_of("refine"), &sub_resolved);
  auto& rf = o.refine;
  rf.enabled = f.boolean("enabled", rf.enabled);
  rf.naive_rollouts = increasing_counts(f, "naive_rollouts", rf.naive_rollouts);
  rf.is_rollouts = increasing_counts(f, "is_rollouts", rf.is_rollouts);
  rf.replications = f.integer_in("replications", rf.replications, 2, 0xFFFF);
  rf.window = f.nonnegative("window", rf.window);
  if (rf.window > 0 && !whole_multiple(rf.window, o.dt))
    throw_input(f.path_of("window"), "window = " + show(rf.window) + " is not a whole number of control.dt = " +
                                         show(o.dt) + " steps");
  if (rf.window > o.horizon * (1 + 1e-12))
    throw_input(f.path_of("window"), "window = " + show(rf.window) + " exceeds the horizon " + show(o.horizon));
  rf.block = f.integer_in("block", rf.block, 1, 1 << 20);
  for (auto counts : {&rf.naive_rollouts, &rf.is_rollouts})
    if ((counts->back() + rf.block - 1) / rf.block > 0xFFFF)
      throw_input(f.path_of("block"), "more than 65535 blocks per estimate; raise the block size");
  auto states = f.integers("states", std::vector<long long>(rf.states.begin(), rf.states.end()));
  const size_t n_states = o.initial_states.size() + o.initial_features.size();
  for (size_t i = 0; i < states.size(); ++i)
    if (states[i] < 0 || (n_states > 0 && size_t(states[i]) >= n_states))
      throw_input(f.path_of("states") + "[" + std::to_string(i) + "]",
                  "expected an index into the " + std::to_string(n_states) +
                      " initial states (initial_states, then initial_features), got " + std::to_string(states[i]));
  rf.states.assign(states.begin(), states.end());
  f.finish();
  if (!r.has("refine")) r.record("refine", sub_resolved);
}

}  // namespace pirl::io
