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
//
// An axis value may carry settings of its own, applied with it:
//
//   "sweep": {"autoencoder.encoder": [[16], {"value": [16, 64, 16], "with": {"autoencoder.polish_steps": 4000}}]}
//
// The point's label names the value alone ("autoencoder.encoder=[16,64,16]");
// its "with" settings are in its config.resolved.json. An explicit --set of a
// key, and the scale's setting of it, win over a "with" setting of it; a
// --set of the swept key itself drops the axis, "with" settings and all.
#pragma once
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "io/config.hpp"

namespace pirl::io {

using Assignment = std::vector<std::pair<std::string, nlohmann::json>>;

struct SweepAxis {
  std::string key;                   // dotted config path, e.g. "train.adam_steps"
  std::vector<nlohmann::json> values;
  std::vector<Assignment> with;      // per value: its own settings (empty: none); as long as values
};

struct SweepPoint {
  std::string label;   // "train.adam_steps=10000,train.lr=0.001"
  std::string slug;    // the label made safe as a folder name
  Assignment assignment;  // one (axis key, value) per axis, in axis order
  Assignment with;        // the settings bound to those values ("with"), in axis order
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
// The same of a config tree already in memory (its "base" chain resolved),
// as if read from the file `source`: relative paths in it (a TorchScript
// module, a data file) resolve against source's folder.
Experiment parse_experiment(nlohmann::json root, const std::string& source,
                            const std::vector<std::string>& overrides = {});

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
// Validates a "sweep" object: keys are dotted paths, values non-empty arrays
// whose elements are values or {"value": v, "with": {"key.path": value, ...}}.
std::vector<SweepAxis> read_sweep(const nlohmann::json& sweep);
// The Cartesian product of the axes, last axis fastest: for each point, the
// index of its value on every axis.
std::vector<std::vector<size_t>> expand_indices(const std::vector<SweepAxis>& axes);
// The same as (key, value) assignments.
std::vector<Assignment> expand_product(const std::vector<SweepAxis>& axes);
std::string label_of(const Assignment& a);
std::string slug_of(const std::string& label);

}  // namespace pirl::io
