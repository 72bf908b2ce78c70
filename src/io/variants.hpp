// Config variants: named scales and parameter sweeps.
//
// A config may carry two optional top-level keys besides its sections:
//
//   "scale": "full"                        which named scale to use ("full" = as written)
//   "scales": {"smoke": {"train.adam_steps": 40, "sweep": {...}}, ...}
//   "sweep": {"train.adam_steps": [10000, 20000], "train.lr": [1e-3, 3e-3]}
//
// A scale is a set of dotted-key assignments applied to the config before it
// is validated; keys given with --set win over the scale. The built-in
// "smoke" scale (tiny step and path counts, for end-to-end checks) applies
// even when the config does not define one; a config's own "smoke" entries
// are applied on top of it.
//
// A config may also start from another one: "base": "value_3d_code.json".
//
// A sweep expands into the Cartesian product of its axes (the last axis
// varies fastest). Every point is validated when the experiment is loaded,
// so a bad value fails in seconds, not after the first runs.
#pragma once
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "io/config.hpp"

namespace pirl::io {

struct SweepAxis {
  std::string key;                   // dotted config path, e.g. "train.adam_steps"
  std::vector<nlohmann::json> values;
};

using Assignment = std::vector<std::pair<std::string, nlohmann::json>>;

struct SweepPoint {
  std::string label;   // "train.adam_steps=10000,train.lr=0.001"
  std::string slug;    // the label made safe as a folder name
  Assignment assignment;
  ExperimentConfig config;
};

struct Experiment {
  ExperimentConfig base;            // the config without its sweep
  std::string scale = "full";
  std::vector<SweepAxis> axes;      // empty: not a sweep
  std::vector<SweepPoint> points;   // product of the axes
  bool is_sweep() const { return !axes.empty(); }
};

// Reads the file, applies --set overrides, the scale and the sweep; validates
// the base config and every sweep point.
Experiment load_experiment(const std::string& path, const std::vector<std::string>& overrides = {});

// ---- the pieces, exposed for tests

// The file's JSON with its "base" chain resolved: {"base": "other.json", ...}
// starts from other.json (relative to this file) and merges this file over
// it (RFC 7386 merge patch: objects merge, arrays and values replace, null
// deletes a key).
nlohmann::json read_config_tree(const std::string& path, int depth = 0);

// Sets root[a][b][c] for key "a.b.c" (array elements by index). `context`
// prefixes error messages (e.g. "--set train.lr").
void set_path(nlohmann::json& root, const std::string& dotted, const nlohmann::json& value,
              const std::string& context);
// The assignments of `scale` (built-in entries first, then the config's).
Assignment scale_assignments(const nlohmann::json& root, const std::string& scale);
// Validates a "sweep" object: keys are dotted paths, values non-empty arrays.
std::vector<SweepAxis> read_sweep(const nlohmann::json& sweep);
// The Cartesian product of the axes, last axis fastest.
std::vector<Assignment> expand_product(const std::vector<SweepAxis>& axes);
std::string label_of(const Assignment& a);
std::string slug_of(const std::string& label);

}  // namespace pirl::io
