#include "io/variants.hpp"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "core/error.hpp"
#include "io/json_reader.hpp"

namespace pirl::io {

namespace {

std::vector<std::string> split_path(const std::string& dotted, const std::string& context) {
  std::vector<std::string> parts;
  std::stringstream ss(dotted);
  std::string part;
  while (std::getline(ss, part, '.')) parts.push_back(part);
  if (parts.empty() || dotted.back() == '.') throw InputError(context + ": empty path component");
  for (const auto& p : parts)
    if (p.empty()) throw InputError(context + ": empty path component");
  return parts;
}

// True when one dotted key is the other or lies inside it ("train" and
// "train.lr"): an explicit --set of either pins the other.
bool overlaps(const std::string& a, const std::string& b) {
  auto inside = [](const std::string& x, const std::string& y) {
    return x.size() > y.size() && x.compare(0, y.size(), y) == 0 && x[y.size()] == '.';
  };
  return a == b || inside(a, b) || inside(b, a);
}

// Tiny but complete: every stage runs, nothing is accurate.
const json& builtin_smoke() {
  static const json s = {{"train.adam_steps", 30},
                         {"train.lbfgs_steps", 5},
                         {"simulate.paths", 16},
                         {"simulate.sample_complexity.paths", json::array({10, 20})}};
  return s;
}

}  // namespace

json read_config_tree(const std::string& path, int depth) {
  json root = read_json_file(path);
  if (!root.is_object()) throw InputError(path + ": expected a JSON object at the top level, got " + show(root));
  if (!root.contains("base")) return root;
  const json& b = root["base"];
  if (!b.is_string()) throw InputError(path + ": base: expected a config file name (a string), got " + show(b));
  if (depth >= 8) throw InputError(path + ": base: more than 8 levels of base configs (a cycle?)");
  const std::filesystem::path file = std::filesystem::path(path).parent_path() / b.get<std::string>();
  if (!std::filesystem::exists(file))
    throw InputError(path + ": base: no such file: " + file.string());
  json merged = read_config_tree(file.string(), depth + 1);
  root.erase("base");
  merged.merge_patch(root);
  return merged;
}

void set_path(json& root, const std::string& dotted, const json& value, const std::string& context) {
  const auto parts = split_path(dotted, context);
  json* node = &root;
  std::string walked;
  for (const auto& p : parts) {
    walked += (walked.empty() ? "" : ".") + p;
    if (node->is_array()) {
      char* end = nullptr;
      long idx = std::strtol(p.c_str(), &end, 10);
      if (*end != '\0' || idx < 0 || size_t(idx) >= node->size())
        throw InputError(context + ": " + walked + ": no such array element (the array has " +
                         std::to_string(node->size()) + ")");
      node = &(*node)[size_t(idx)];
    } else {
      if (node->is_null()) *node = json::object();
      if (!node->is_object()) throw InputError(context + ": " + walked + ": parent is not an object");
      node = &(*node)[p];
    }
  }
  *node = value;
}

Assignment scale_assignments(const json& root, const std::string& scale) {
  Assignment out;
  if (scale == "full") return out;
  bool known = false;
  if (scale == "smoke") {
    known = true;
    for (auto it = builtin_smoke().begin(); it != builtin_smoke().end(); ++it) out.emplace_back(it.key(), it.value());
  }
  if (root.contains("scales")) {
    const json& scales = root["scales"];
    if (!scales.is_object()) throw_input("scales", "expected an object of named scales, got " + show(scales));
    for (auto it = scales.begin(); it != scales.end(); ++it) {
      if (!it.value().is_object())
        throw_input("scales." + it.key(), "expected an object of \"key.path\": value, got " + show(it.value()));
      if (it.key() == "full") throw_input("scales.full", "\"full\" is the config as written and cannot be redefined");
    }
    if (scales.contains(scale)) {
      known = true;
      const json& s = scales[scale];
      for (auto it = s.begin(); it != s.end(); ++it) out.emplace_back(it.key(), it.value());
    }
  }
  if (!known) {
    std::string have = "full, smoke";
    if (root.contains("scales"))
      for (auto it = root["scales"].begin(); it != root["scales"].end(); ++it)
        if (it.key() != "smoke") have += ", " + it.key();
    throw_input("scale", "unknown scale " + show(json(scale)) + " (this config has: " + have + ")");
  }
  return out;
}

namespace {

// {"value": v, "with": {...}}: an axis value with settings of its own.
bool is_bound_value(const json& v) {
  return v.is_object() && v.size() == 2 && v.contains("value") && v.contains("with");
}

}  // namespace

std::vector<SweepAxis> read_sweep(const json& sweep) {
  if (!sweep.is_object() || sweep.empty())
    throw_input("sweep", "expected a non-empty object of \"key.path\": [values...], got " + show(sweep));
  std::vector<SweepAxis> axes;
  for (auto it = sweep.begin(); it != sweep.end(); ++it) {
    const std::string path = "sweep." + it.key();
    split_path(it.key(), path);
    if (!it.value().is_array() || it.value().empty())
      throw_input(path, "expected a non-empty array of values, got " + show(it.value()));
    if (it.key() == "sweep" || it.key().rfind("scale", 0) == 0)
      throw_input(path, "cannot sweep over the sweep or the scale itself");
    SweepAxis a;
    a.key = it.key();
    for (size_t i = 0; i < it.value().size(); ++i) {
      const json& v = it.value()[i];
      Assignment with;
      if (is_bound_value(v)) {
        const std::string wpath = path + "[" + std::to_string(i) + "].with";
        const json& w = v["with"];
        if (!w.is_object() || w.empty())
          throw_input(wpath, "expected a non-empty object of \"key.path\": value, got " + show(w));
        for (auto wt = w.begin(); wt != w.end(); ++wt) {
          split_path(wt.key(), wpath + "." + wt.key());
          if (wt.key() == "sweep" || wt.key().rfind("scale", 0) == 0)
            throw_input(wpath + "." + wt.key(), "cannot set the sweep or the scale from a sweep value");
          for (auto other = sweep.begin(); other != sweep.end(); ++other)
            if (overlaps(wt.key(), other.key()))
              throw_input(wpath + "." + wt.key(), "sets the swept key " + other.key() + " (a value's settings may not)");
          with.emplace_back(wt.key(), wt.value());
        }
        a.values.push_back(v["value"]);
      } else {
        a.values.push_back(v);
      }
      a.with.push_back(std::move(with));
    }
    axes.push_back(std::move(a));
  }
  size_t n = 1;
  for (const auto& a : axes) {
    n *= a.values.size();
    if (n > 10000) throw_input("sweep", "more than 10000 points in the product of the axes");
  }
  return axes;
}

std::vector<std::vector<size_t>> expand_indices(const std::vector<SweepAxis>& axes) {
  std::vector<std::vector<size_t>> out;
  if (axes.empty()) return out;
  std::vector<size_t> idx(axes.size(), 0);
  while (true) {
    out.push_back(idx);
    size_t d = axes.size();
    while (d > 0) {
      --d;
      if (++idx[d] < axes[d].values.size()) break;
      idx[d] = 0;
      if (d == 0) return out;
    }
  }
}

std::vector<Assignment> expand_product(const std::vector<SweepAxis>& axes) {
  std::vector<Assignment> out;
  for (const auto& idx : expand_indices(axes)) {
    Assignment a;
    for (size_t i = 0; i < axes.size(); ++i) a.emplace_back(axes[i].key, axes[i].values[idx[i]]);
    out.push_back(std::move(a));
  }
  return out;
}

std::string label_of(const Assignment& a) {
  std::string s;
  for (const auto& [k, v] : a) s += (s.empty() ? "" : ",") + k + "=" + (v.is_string() ? v.get<std::string>() : v.dump());
  return s;
}

std::string slug_of(const std::string& label) {
  std::string s;
  for (char c : label) {
    bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '-' ||
              c == '_' || c == '=';
    s += ok ? c : '_';
  }
  if (s.size() > 120) s = s.substr(0, 120);
  return s;
}

ExperimentConfig load_config(const std::string& path, const std::vector<std::string>& overrides) {
  return load_experiment(path, overrides).base;
}

Experiment load_experiment(const std::string& path, const std::vector<std::string>& overrides) {
  return parse_experiment(read_config_tree(path), path, overrides);
}

Experiment parse_experiment(json root, const std::string& path, const std::vector<std::string>& overrides) {
  std::vector<std::string> explicit_keys;
  for (const auto& o : overrides) {
    apply_override(root, o);
    explicit_keys.push_back(o.substr(0, o.find('=')));
  }
  // Whether `key` is, lies inside or contains one of `keys`.
  auto covered = [](const std::vector<std::string>& keys, const std::string& key) {
    return std::any_of(keys.begin(), keys.end(), [&](const std::string& e) { return overlaps(e, key); });
  };
  auto pinned = [&](const std::string& key) { return covered(explicit_keys, key); };

  Experiment ex;
  if (root.contains("scale")) {
    if (!root["scale"].is_string()) throw_input("scale", "expected a scale name (a string), got " + show(root["scale"]));
    ex.scale = root["scale"].get<std::string>();
  }
  // Keys the scale sets: a swept value's "with" settings yield to them (a
  // smoke scale stays tiny), as everything yields to --set.
  std::vector<std::string> scale_keys;
  for (const auto& [key, value] : scale_assignments(root, ex.scale)) {
    scale_keys.push_back(key);
    if (!pinned(key)) set_path(root, key, value, "scales." + ex.scale + "." + key);
  }
  auto scaled = [&](const std::string& key) { return covered(scale_keys, key); };
  root.erase("scale");
  root.erase("scales");

  json sweep_json;
  if (root.contains("sweep")) {
    sweep_json = root["sweep"];
    root.erase("sweep");
    for (auto& a : read_sweep(sweep_json))
      if (!pinned(a.key)) ex.axes.push_back(std::move(a));
  }

  ex.base = parse_config(root, path);
  ex.base.resolved["scale"] = ex.scale;
  if (!sweep_json.is_null()) ex.base.resolved["sweep"] = sweep_json;
  for (const auto& idx : expand_indices(ex.axes)) {
    SweepPoint p;
    for (size_t i = 0; i < ex.axes.size(); ++i) {
      const SweepAxis& ax = ex.axes[i];
      p.assignment.emplace_back(ax.key, ax.values[idx[i]]);
      for (const auto& [key, value] : ax.with[idx[i]]) {
        if (pinned(key) || scaled(key)) continue;
        for (const auto& [k2, v2] : p.with)
          if (overlaps(key, k2) && !(key == k2 && value == v2))
            throw_input("sweep." + ax.key,
                        "the settings of two swept values conflict: " + k2 + " and " + key + " (point " +
                            label_of(p.assignment) + ")");
        p.with.emplace_back(key, value);
      }
    }
    p.label = label_of(p.assignment);
    p.slug = slug_of(p.label);
    json point = root;
    for (const auto& [key, value] : p.assignment) set_path(point, key, value, "sweep." + key);
    for (const auto& [key, value] : p.with) set_path(point, key, value, "sweep point " + p.label + ": with " + key);
    try {
      p.config = parse_config(point, path);
    } catch (const InputError& e) {
      throw InputError("sweep point " + p.label + ": " + e.what());
    }
    p.config.resolved["scale"] = ex.scale;
    p.config.resolved["sweep_point"] = p.label;
    ex.points.push_back(std::move(p));
  }
  return ex;
}

}  // namespace pirl::io
