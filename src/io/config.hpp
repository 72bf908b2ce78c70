// An experiment config: JSON -> validated Options structs.
//
// Unknown keys, wrong shapes, non-finite numbers, bad step sizes and
// dimension mismatches are rejected with an InputError that names the JSON
// path, the value and the rule broken.
#pragma once
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/options.hpp"
#include "features/options.hpp"
#include "io/json_reader.hpp"
#include "reduction/reduce.hpp"
#include "reference/options.hpp"
#include "sampling/options.hpp"
#include "systems/options.hpp"
#include "training/options.hpp"

namespace pirl::io {

struct ProblemOptions {
  reduction::ProblemKind kind = reduction::ProblemKind::value;
  // Value problems: final time T (data at t ∈ [0, T], horizon T - t).
  // Safety problems: the longest outlook horizon (F(ξ, t) for t ∈ [0, T]).
  double T = 1.0;
};

// The data grid: a tensor grid over features, and times.
struct GridOptions {
  std::vector<std::vector<double>> xi;  // one axis per feature
  std::vector<double> t;                // increasing, uniform
  double dt = 0.1;                      // spacing of t
};

struct EvaluateOptions {
  std::vector<double> test_t;  // time slices reported as test errors (on the t grid)
  // End-to-end errors at states: `states` draws x uniform in [states_lower,
  // states_upper] (seeded), and the PINN at (p(x), t) is compared with an
  // exact reference at (ξ(x), t), ξ the truth's features. This covers what
  // the grid errors cannot: a learned feature map, whose own grid and
  // reduced model are not the ground truth. 0: off.
  int64_t states = 0;
  std::vector<double> states_lower, states_upper;  // n entries each
  // The truth: features and cost of the same system whose reduction is exact
  // (analytic). Absent: the config's own features and cost.
  bool has_truth = false;
  systems::FeatureSpec truth_features;
  systems::CostSpec truth_cost;
  // The independent full-dimensional check (training/full_check.hpp): at
  // full_check_states states on level sets of the grid box, full_check_paths
  // paths of the full SDE each against the PINN, at the test slices. 0: off.
  int64_t full_check_states = 0;
  int64_t full_check_paths = 1000;
  double full_check_scale = 1.0;
};

struct ExperimentConfig {
  std::string name;
  std::string source;  // file it came from
  std::string device = "cpu";  // tensor device (core/device.hpp); --device overrides it
  ProblemOptions problem;
  std::string module;  // the problem module (systems/user_module.hpp), resolved; empty: none
  systems::SystemOptions system;
  systems::FeatureSpec features;
  systems::CostSpec cost;
  GridOptions grid;
  reduction::ReductionOptions reduction;
  sampling::SimulateOptions simulate;
  reference::ReferenceOptions reference;
  training::TrainOptions train;
  EvaluateOptions evaluate;
  control::ControlOptions control;
  features::FeaturesOptions autoencoder;  // `pirl features`
  nlohmann::json resolved;  // every default filled in

  int n() const { return system.dim; }
  int k() const { return int(grid.xi.size()); }
};

// Reads the file, applies --set overrides and the config's scale, validates.
// A sweep in the file is dropped (see io/variants.hpp: load_experiment).
ExperimentConfig load_config(const std::string& path, const std::vector<std::string>& overrides = {});
ExperimentConfig parse_config(const nlohmann::json& root, const std::string& source);

// control.model or --model as ControlOptions::model_file: "train" is the
// empty path (train the value model in the run), anything else a file.
std::string value_model_file(const std::string& spelling);

// Section parsers (one file each); they fill their part of `cfg` and may use
// the sections parsed before them (problem, system, features, cost, grid).
void parse_module(ObjectReader& r, ExperimentConfig& cfg);  // the top-level "module" key
void parse_system(ObjectReader& r, ExperimentConfig& cfg);
void parse_features(ObjectReader& r, ExperimentConfig& cfg);
void parse_cost(ObjectReader& r, ExperimentConfig& cfg);
void parse_reduction(ObjectReader& r, ExperimentConfig& cfg);
void parse_simulate(ObjectReader& r, ExperimentConfig& cfg);
void parse_reference(ObjectReader& r, ExperimentConfig& cfg);
void parse_train(ObjectReader& r, ExperimentConfig& cfg);
void parse_control(ObjectReader& r, ExperimentConfig& cfg);
void parse_autoencoder(ObjectReader& r, ExperimentConfig& cfg);
void parse_evaluate(ObjectReader& r, ExperimentConfig& cfg);

// n numbers, or one number for every coordinate (a box's bound).
std::vector<double> box_bound(ObjectReader& r, const std::string& key, int n, double def);

// Parses the required object `key` of r with `fn`, then rejects its unknown keys.
void parse_required_section(ObjectReader& r, const std::string& key, void (*fn)(ObjectReader&, ExperimentConfig&),
                            ExperimentConfig& cfg);

// Number of features a spec defines.
int feature_count(const systems::FeatureSpec& f);

// Axis from {"min", "max", "step"} or {"values": [...]}.
std::vector<double> parse_axis(ObjectReader r);

}  // namespace pirl::io
