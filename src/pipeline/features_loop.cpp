#include "pipeline/features_loop.hpp"

#include <algorithm>
#include <iomanip>
#include <sstream>

#include "core/error.hpp"
#include "core/format.hpp"
#include "core/rng.hpp"
#include "core/rng_streams.hpp"
#include "core/timer.hpp"
#include "io/features_report.hpp"
#include "io/json_reader.hpp"
#include "pipeline/control.hpp"
#include "sampling/start_points.hpp"
#include "systems/features.hpp"

namespace pirl::pipeline {

namespace {

using json = nlohmann::json;

// The run configs of the two pipelines, from the features config with every
// default filled in.
//   learned:  features = encoder.pt (TorchScript), cost = its decoder, the
//             feature grid spanning the held-out states' ξ̂ with as many
//             points per axis as the analytic grid; the truth for the state
//             evaluation is the config's analytic features and cost.
//   analytic: the config's own features and cost.
// Both evaluate at the same states of the autoencoder's box, unless the
// config names its own evaluate.states.
bool has_control(const io::ExperimentConfig& cfg) {
  return !cfg.control.initial_states.empty() || !cfg.control.initial_features.empty();
}

json pipeline_config(const io::ExperimentConfig& cfg, bool learned, const std::filesystem::path& encoder,
                     const Eigen::VectorXd& lo, const Eigen::VectorXd& hi, double sample_scale) {
  const auto& o = cfg.autoencoder;
  json c = cfg.resolved;
  c.erase("autoencoder");
  c["name"] = cfg.name + (learned ? "_learned" : "_analytic");
  if (!cfg.resolved.contains("evaluate") || !cfg.resolved["evaluate"].contains("states"))
    c["evaluate"]["states"] = {{"count", 2000}, {"lower", o.lower}, {"upper", o.upper}};
  if (has_control(cfg) && !cfg.control.initial_features.empty()) {
    // Feature values are the analytic features': both pipelines start from
    // the same states, their minimum-norm lifts.
    const auto analytic = systems::make_features(cfg.features, cfg.n());
    json states = c["control"].value("initial_states", json::array());
    for (const auto& x : sampling::lift_starts(*analytic, cfg.control.initial_features, sampling::Lift::min_norm,
                                               Eigen::VectorXd()))
      states.push_back(std::vector<double>(x.data(), x.data() + x.size()));
    c["control"]["initial_states"] = states;
    c["control"].erase("initial_features");
  }
  if (!learned) return c;
  c["evaluate"]["truth"] = {{"features", cfg.resolved["features"]}, {"cost", cfg.resolved["cost"]}};
  // Relative to the config, which is written beside encoder.pt: the run
  // folder stays relocatable.
  c["features"] = {{"type", "torchscript"}, {"path", encoder.filename().string()}, {"k", o.k}};
  c["cost"] = {{"type", "decoder"}, {"path", encoder.filename().string()}};
  json axes = json::array();
  for (int i = 0; i < o.k; ++i) {
    const size_t points = size_t(i) < cfg.grid.xi.size() ? std::max<size_t>(2, cfg.grid.xi[size_t(i)].size()) : 9;
    std::vector<double> v(points);
    for (size_t q = 0; q < points; ++q) v[q] = lo[i] + (hi[i] - lo[i]) * double(q) / double(points - 1);
    axes.push_back({{"values", v}});
  }
  c["grid"]["xi"] = axes;
  // The learned map is reduced by autograd, on level sets sampled within the
  // box's scale (it was never fitted outside the box).
  c["reduction"]["method"] = "autograd";
  c["reduction"]["sample_scale"] = sample_scale;
  // A learned map is an approximation by design: its run goes on with the
  // fitted reduced model, and the truth's state evaluation measures it.
  c["reduction"]["allow_inexact"] = true;
  return c;
}

// The learned pipeline evaluates the decoder as its cost over the whole box
// [lo, hi] of the learned features, and the features' image of the state box
// fills only part of it: off that support a decoder can extrapolate far out
// of the cost's range (a negative cost makes exp(-V) overflow). Its range at
// uniform points of the box, against the training costs', is recorded, and a
// warning is given when it leaves that range by more than the range's width.
void decoder_range(const LoopInputs& in, io::FeaturesRestart& best, const Eigen::VectorXd& lo,
                   const Eigen::VectorXd& hi, uint64_t seed, io::FeaturesLoopSummary& l) {
  const int64_t k = in.cfg.autoencoder.k;
  Eigen::MatrixXd B(20000, k);
  RandomStream rs(seed, streams::kDecoderRangeCheck, 0);
  for (int64_t r = 0; r < B.rows(); ++r)
    for (int i = 0; i < k; ++i) B(r, i) = lo[i] + (hi[i] - lo[i]) * rs.uniform();
  const Eigen::VectorXd g = features::decode(best.res.model, B);
  const double cmin = in.data.c_train.minCoeff(), cmax = in.data.c_train.maxCoeff(), width = cmax - cmin;
  l.decoder_min = g.minCoeff();
  l.decoder_max = g.maxCoeff();
  l.train_cost_min = cmin;
  l.train_cost_max = cmax;
  l.leaves_cost_range = l.decoder_min < cmin - width || l.decoder_max > cmax + width;
  if (l.leaves_cost_range)
    l.warning = "the decoder, the learned pipeline's cost, ranges over [" + format_number(l.decoder_min, 3) + ", " +
                format_number(l.decoder_max, 3) + "] on the box of the learned features, against [" + format_number(cmin, 3) + ", " +
                format_number(cmax, 3) +
                "] for the training costs: off the features' support it extrapolates, and the "
                "learned pipeline may fail there (metrics.json: pipeline.decoder_on_grid_box)\n";
}

}  // namespace

io::FeaturesLoopSummary closing_loop(const LoopInputs& in, io::FeaturesRestart& best, const io::RunDir& dir,
                                     const RunContext& ctx, const FeaturesRunOptions& opt) {
  Stopwatch loop_clock;
  std::ostream& log = *ctx.log;
  io::FeaturesLoopSummary l;
  l.test_t = in.cfg.evaluate.test_t.front();
  const Eigen::VectorXd lo = best.L.colwise().minCoeff(), hi = best.L.colwise().maxCoeff();
  decoder_range(in, best, lo, hi, ctx.seed, l);
  if (l.leaves_cost_range) log << "features: warning: " << l.warning;
  for (bool learned : {true, false}) {
    const std::string name = learned ? "learned" : "analytic";
    const auto cfg_path = dir.file("pipeline_" + name + ".json");
    const json record = pipeline_config(in.cfg, learned, in.encoder, lo, hi, in.sample_scale);
    dir.write_json("pipeline_" + name + ".json", record);
    if (!opt.quiet) log << "\n=== pipeline on the " << name << " features: pirl run " << cfg_path.string() << "\n";
    // As if loaded from the record: its relative paths (encoder.pt) resolve
    // against the run directory.
    const io::ExperimentConfig pc = io::parse_experiment(record, cfg_path.string()).base;
    if (opt.check_resources) opt.check_resources(pc);
    const io::RunDir sub(dir.path() / ("pipeline_" + name));
    RunContext pctx = ctx;
    pctx.device = pc.device;  // the run's own device, as a command's context of its config has
    RunOptions ro;
    if (opt.run_options) ro = opt.run_options(sub);
    ro.dir = &sub;
    l.runs.push_back({name, cfg_path.filename().string(), run(pc, pctx, ro), std::nullopt});
    if (has_control(pc)) {
      if (!opt.quiet) log << "\n=== control on the " << name << " features: pirl control " << cfg_path.string()
                          << " --model " << sub.file("model.pt").string() << "\n";
      ControlRunOptions co;
      co.model_file = sub.file("model.pt").string();
      co.open_dir = [&] { return io::RunDir(sub.path() / "control"); };
      l.runs.back().control = control(pc, pctx, co);
    }
  }
  l.wall_s = loop_clock.seconds();
  return l;
}

}  // namespace pirl::pipeline
