// pirl features CONFIG [--resume] [--points N,N]: learns features ξ̂ = p_θ(x) with the
// autoencoder-like network (features/learn.hpp), exports the encoder as
// TorchScript (encoder.pt, usable as features.type = "torchscript"), and
// measures what it learned against the config's analytic features: the
// representation error, the reconstruction error of the cost, and the
// Assumption-1 spread computed by the reduce machinery on the learned map.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <numeric>
#include <set>
#include <sstream>
#include <thread>

#include "app/commands.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/machine.hpp"
#include "core/progress.hpp"
#include "core/rng.hpp"
#include "core/timer.hpp"
#include "features/learn.hpp"
#include "io/config.hpp"
#include "io/json_reader.hpp"
#include "io/plot.hpp"
#include "io/run_report.hpp"
#include "io/reduced_model_json.hpp"
#include "models/jet.hpp"
#include "reduction/reduce.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::app {

namespace {

using json = nlohmann::json;

// The training states: the box's grid, or uniform draws (Philox stream 0xFEA7).
Eigen::MatrixXd box_states(const features::FeaturesOptions& o, int n, uint64_t seed) {
  if (o.grid_step > 0) {
    std::vector<int64_t> counts(static_cast<size_t>(n));
    for (int j = 0; j < n; ++j) counts[size_t(j)] = features::grid_axis_count(o, size_t(j));
    const auto total = int64_t(features::grid_state_count(o));  // ≤ 2^26, checked at load
    Eigen::MatrixXd X(total, n);
    for (int64_t r = 0; r < total; ++r) {
      int64_t q = r;
      for (int j = n - 1; j >= 0; --j) {
        X(r, j) = o.lower[size_t(j)] + double(q % counts[size_t(j)]) * o.grid_step;
        q /= counts[size_t(j)];
      }
    }
    return X;
  }
  Eigen::MatrixXd X(o.samples, n);
  RandomStream rng(seed, 0xFEA7u);
  for (int64_t r = 0; r < o.samples; ++r)
    for (int j = 0; j < n; ++j) X(r, j) = o.lower[size_t(j)] + (o.upper[size_t(j)] - o.lower[size_t(j)]) * rng.uniform();
  return X;
}

std::string fmt(double v, int digits = 4) {
  std::ostringstream s;
  s << std::setprecision(digits) << v;
  return s.str();
}

// Closing the loop (autoencoder.pipeline): the run configs of the two
// pipelines, from the features config with every default filled in.
//   learned:  features = encoder.pt (TorchScript), cost = its decoder, the
//             feature grid spanning the held-out states' ξ̂ with as many
//             points per axis as the analytic grid; the truth for the state
//             evaluation is the config's analytic features and cost.
//   analytic: the config's own features and cost.
// Both evaluate at the same states of the autoencoder's box, unless the
// config names its own evaluate.states.
json pipeline_config(const io::ExperimentConfig& cfg, bool learned, const std::filesystem::path& encoder,
                     const Eigen::VectorXd& lo, const Eigen::VectorXd& hi, double sample_scale) {
  const auto& o = cfg.autoencoder;
  json c = cfg.resolved;
  c.erase("autoencoder");
  c["name"] = cfg.name + (learned ? "_learned" : "_analytic");
  if (!cfg.resolved.contains("evaluate") || !cfg.resolved["evaluate"].contains("states"))
    c["evaluate"]["states"] = {{"count", 2000}, {"lower", o.lower}, {"upper", o.upper}};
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
  return c;
}

// loss_history.csv: step, total loss, L_RC, L_CT.
std::string loss_history_csv(const std::vector<std::array<double, 4>>& history) {
  std::ostringstream s;
  s << "step,loss,rc,ct\n" << std::setprecision(10);
  for (const auto& h : history) s << int64_t(h[0]) << "," << h[1] << "," << h[2] << "," << h[3] << "\n";
  return s.str();
}

}  // namespace

void add_features_options(cxxopts::Options& o) {
  o.add_options()("resume",
                  "continue from <out>/checkpoint.pt; for a sweep: keep the finished points, resume or run the others")(
      "points", "for a sweep: run only these points (1-based, comma-separated), e.g. to run them in parallel processes",
      cxxopts::value<std::vector<int>>());
}

namespace {

// Each restart trains in a folder of its own (the run folder itself when
// there is one) and keeps its checkpoints there.
std::filesystem::path restart_folder(const features::FeaturesOptions& o, const std::filesystem::path& dir, int64_t r) {
  return o.restarts == 1 ? dir : dir / ("restart_" + std::to_string(r + 1));
}

bool has_checkpoint(const std::filesystem::path& d) {
  return std::filesystem::exists(d / "checkpoint.pt") || std::filesystem::exists(d / "checkpoint.prev.pt");
}

// Whether --resume has something to continue from in `dir`.
bool has_features_checkpoint(const features::FeaturesOptions& o, const std::filesystem::path& dir) {
  return has_checkpoint(restart_folder(o, dir, 0));
}

// One feature-learning run of a validated config into `dir`; returns its
// metrics.json.
json learn_features(const CommandArgs& a, const io::ExperimentConfig& cfg, const io::RunDir& dir, bool resume) {
  Stopwatch total;
  const auto& o = cfg.autoencoder;
  RunContext ctx = a.context(cfg);
  std::ostream& log = *ctx.log;
  const int n = cfg.n();
  const bool safety = cfg.problem.kind == reduction::ProblemKind::safety;
  const systems::Sde sde = systems::Sde::from_options(cfg.system, safety);
  const auto truth = systems::make_features(cfg.features, n, run_device(ctx));
  const systems::FeatureCost cost(cfg.cost);
  auto restart_dir = [&](int64_t r) { return restart_folder(o, dir.path(), r); };
  if (resume && !has_features_checkpoint(o, dir.path()))
    throw InputError("--resume: no checkpoint in " + restart_dir(0).string() + ": nothing to resume");

  // States, split into training and held-out by a seeded permutation.
  Eigen::MatrixXd X = box_states(o, n, a.seed);
  const int64_t N = X.rows();
  const std::vector<int64_t> perm = shuffled_indices(N, a.seed, 0x5917u);
  const int64_t n_test_all = std::max<int64_t>(2, int64_t(std::round(o.held_out * double(N))));
  const int64_t n_test = std::min(n_test_all, o.eval_states), n_train = N - n_test_all;
  if (n_train < 2) throw_input("autoencoder.held_out", "leaves fewer than 2 training states");
  features::FeaturesData data;
  data.train.resize(n_train, n);
  data.c_train.resize(n_train);
  data.test.resize(n_test, n);
  data.c_test.resize(n_test);
  data.xi_test.resize(n_test, truth->output_dim());
  auto c_of = [&](const Eigen::VectorXd& x) {
    Eigen::VectorXd xi = truth->value(x);
    return std::pair<double, Eigen::VectorXd>(cost.running(xi), xi);
  };
  for (int64_t r = 0; r < n_train; ++r) {
    data.train.row(r) = X.row(perm[size_t(n_test_all + r)]);
    data.c_train[r] = c_of(data.train.row(r).transpose()).first;
  }
  for (int64_t r = 0; r < n_test; ++r) {
    data.test.row(r) = X.row(perm[size_t(r)]);
    auto [c, xi] = c_of(data.test.row(r).transpose());
    data.c_test[r] = c;
    data.xi_test.row(r) = xi.transpose();
  }
  X.resize(0, 0);
  if (o.polish_steps > 0 && o.polish_sampling == "sobol") {  // one set for every restart, from --seed
    data.polish = features::sobol_box_states(o, n, o.polish_states, a.seed);
    data.c_polish.resize(data.polish.rows());
    for (int64_t r = 0; r < data.polish.rows(); ++r) data.c_polish[r] = c_of(data.polish.row(r).transpose()).first;
  }
  log << "features: " << n_train << " training and " << n_test << " held-out states in " << n
      << " dimensions; encoder " << json(o.encoder).dump() << " -> k = " << o.k << ", decoder "
      << json(o.decoder).dump() << ", loss " << o.loss << "\n";

  // Held-out measures of one trained model, through its exported
  // TorchScript file (the object a config would load): the representation
  // and reconstruction errors, and Assumption 1 by the reduce machinery.
  const auto enc_path = dir.file("encoder.pt");
  reduction::ReductionOptions ro = cfg.reduction;
  ro.method = reduction::ReductionOptions::Method::autograd;
  double half = 0.0;
  for (int j = 0; j < n; ++j) half += 0.5 * (o.upper[size_t(j)] - o.lower[size_t(j)]) / n;
  ro.sample_scale = o.reduce_scale * half;
  systems::CostSpec placeholder;  // the learned cost is the decoder; reduce only carries it along
  placeholder.kind = systems::CostSpec::Kind::quadratic;
  placeholder.weights = Eigen::VectorXd::Zero(o.k);
  struct Candidate {
    features::FeaturesTrainResult res;
    uint64_t seed = 0;
    Eigen::MatrixXd L;
    Eigen::VectorXd rhat;
    features::Representation rep;
    double rec = 0.0, spread = 0.0;
    reduction::ReductionSummary red;
    features::RefitSummary refit;
    std::string reduce_error;  // why the reduce check failed (spread = inf), if it did
  };
  // The range of ξ̂ over the held-out states: the decoder's domain as a cost.
  auto export_encoder = [&](Candidate& c) {
    const Eigen::VectorXd lo = c.L.colwise().minCoeff(), hi = c.L.colwise().maxCoeff();
    models::export_encoder_torchscript(c.res.model, enc_path.string(), {lo.data(), lo.data() + lo.size()},
                                       {hi.data(), hi.data() + hi.size()});  // written under a temporary name and renamed
  };
  // The decoder refit (autoencoder.refit_steps), of the kept restart only:
  // it fits the decoder alone, so it changes neither the features nor their
  // Assumption-1 spread, by which the restarts are ranked.
  // The decoder's reconstruction of the held-out costs from their features c.L.
  auto reconstruct = [&](Candidate& c) {
    c.rhat = features::decode(c.res.model, c.L);
    c.rec = features::reconstruction_error_pct(c.rhat, data.c_test);
  };
  auto refit = [&](Candidate& c) {
    c.refit = features::refit_decoder(c.res.model, o, data, ctx);
    log << "features: decoder refit, " << c.refit.steps << " steps: L_RC " << fmt(c.refit.rc_before, 3) << " -> "
        << fmt(c.refit.rc_after, 3) << " (" << fmt(c.refit.train_s, 3) << " s)\n";
    reconstruct(c);
    export_encoder(c);
  };
  auto evaluate = [&](Candidate& c) {
    c.L = features::encode(c.res.model, data.test);
    export_encoder(c);
    reconstruct(c);
    c.rep = features::representation_error(c.L, data.xi_test);
    systems::TorchScriptFeatures learned(enc_path.string(), n, int(o.k), "encoder.pt", run_device(ctx));
    std::vector<std::vector<double>> levels(size_t(o.k));
    for (int i = 0; i < o.k; ++i) {
      std::vector<double> v(c.L.col(i).data(), c.L.col(i).data() + c.L.rows());
      std::sort(v.begin(), v.end());
      for (int64_t l = 0; l < o.reduce_levels; ++l) {
        const double q = 0.1 + 0.8 * double(l) / double(o.reduce_levels - 1);
        levels[size_t(i)].push_back(v[size_t(std::min<double>(double(v.size() - 1), q * double(v.size() - 1)))]);
      }
    }
    // A restart whose features the reduce machinery cannot sample (a level
    // set the lift does not reach) is ranked last, not fatal: another may do.
    try {
      c.red = reduction::reduce(sde, learned, systems::FeatureCost(placeholder), cfg.problem.kind, levels, ro, ctx);
      c.spread = 0.0;
      for (const auto& f : c.red.features) c.spread = std::max({c.spread, f.spread_a, f.spread_drift});
    } catch (const RuntimeFailure& e) {
      c.reduce_error = e.what();
      c.spread = std::numeric_limits<double>::infinity();
      log << "features: the reduce check failed on these features: " << c.reduce_error << "\n";
    }
  };

  // Training, once per restart; the smallest Assumption-1 spread is kept.
  dir.write_resolved_config(cfg.resolved, a.command, a.seed, a.threads);
  Candidate best;
  json restarts = json::array();
  double train_total = 0.0, eval_total = 0.0;
  int64_t kept = -1;
  // Interrupted in the training or after it (the evaluation, the refit):
  // the checkpoint written at the training's end serves the resume.
  auto resumable = [&](const char* note, const auto& step) {
    try {
      step();
    } catch (const Interrupted& e) {
      throw Interrupted(e.signal(), std::string(e.what()) + note + "\nresume with: " + a.command_line({"--resume"}));
    }
  };
  const char* after_training = "; the checkpoint holds the trained encoder, so --resume redoes only the refit and the evaluation";
  for (int64_t r = 0; r < o.restarts; ++r) {
    Candidate c;
    c.seed = a.seed + uint64_t(r);  // restart i (1-based) trains with seed + i - 1
    RunContext rctx = ctx;
    rctx.seed = c.seed;
    const auto rdir = restart_dir(r);
    if (o.restarts > 1) {
      std::filesystem::create_directories(rdir);
      log << "features: restart " << r + 1 << "/" << o.restarts << " (seed " << c.seed << ")\n";
    }
    resumable("", [&] { c.res = features::train_features(sde, o, data, rctx, {rdir, resume && has_checkpoint(rdir), 100}); });
    Stopwatch eval_clock;
    resumable(after_training, [&] { evaluate(c); });
    eval_total += eval_clock.seconds();
    train_total += c.res.train_s;
    restarts.push_back({{"seed", c.seed}, {"assumption1_spread", std::isfinite(c.spread) ? json(c.spread) : json()},
                        {"reconstruction_err_pct", c.rec}, {"representation_err_pct", c.rep.pct},
                        {"train_s", c.res.train_s}});
    if (!c.reduce_error.empty()) restarts.back()["reduce_error"] = c.reduce_error;
    if (o.restarts > 1)
      log << "features: restart " << r + 1 << ": Assumption-1 spread " << fmt(c.spread, 3) << ", reconstruction "
          << fmt(c.rec, 3) << "%" << (o.refit_steps > 0 ? " (before the refit)" : "") << "\n";
    if (kept < 0 || c.spread < best.spread) {
      best = std::move(c);
      kept = r;
    }
  }
  if (!best.reduce_error.empty()) {
    dir.write_text("loss_history.csv", loss_history_csv(best.res.history));
    throw RuntimeFailure("features: the reduce check failed on the learned features of every restart (" +
                         best.reduce_error + "); the first restart's losses are in " +
                         dir.file("loss_history.csv").string());
  }
  // encoder.pt holds the last evaluated restart's network; the kept one's,
  // refitted (which exports it again), or as it is if it was another.
  if (o.refit_steps > 0) {
    Stopwatch refit_clock;
    resumable(after_training, [&] { refit(best); });
    eval_total += refit_clock.seconds();
    restarts[size_t(kept)]["reconstruction_after_refit_pct"] = best.rec;
  } else if (kept != o.restarts - 1) {
    export_encoder(best);
  }
  const auto& res = best.res;
  const Eigen::MatrixXd& L = best.L;
  const Eigen::VectorXd& rhat = best.rhat;
  const auto& rep = best.rep;
  const double rec = best.rec, spread = best.spread;
  const auto& red = best.red;
  const double eval_s = eval_total;

  json metrics;
  metrics["representation_err_pct"] = rep.pct;
  metrics["representation_err_pct_per_feature"] = rep.per_feature_pct;
  metrics["feature_mse"] = rep.mse;
  metrics["per_feature"] = json::array();  // the same, one object per analytic feature (for reports)
  for (size_t i = 0; i < rep.mse.size(); ++i)
    metrics["per_feature"].push_back(
        {{"feature", int(i) + 1}, {"mse", rep.mse[i]}, {"representation_err_pct", rep.per_feature_pct[i]}});
  metrics["reconstruction_err_pct"] = rec;
  if (o.refit_steps > 0)
    metrics["refit"] = {{"steps", best.refit.steps},
                        {"lbfgs_restarts", best.refit.lbfgs_restarts},
                        {"starts", o.refit_starts},
                        {"start_rc", best.refit.start_rc},
                        {"start_kept", best.refit.start_kept},
                        {"rc_before", best.refit.rc_before},
                        {"rc_after", best.refit.rc_after},
                        {"train_s", best.refit.train_s}};
  metrics["assumption1_spread"] = spread;
  metrics["assumption1"] = {{"spread_a", json::array()}, {"spread_drift", json::array()},
                            {"cross_diffusion", red.model.cross_diffusion}, {"tolerance", ro.tolerance},
                            {"exact", red.model.exact}};
  for (const auto& f : red.features) {
    metrics["assumption1"]["spread_a"].push_back(f.spread_a);
    metrics["assumption1"]["spread_drift"].push_back(f.spread_drift);
  }
  metrics["train_s"] = train_total;  // every restart's training
  metrics["restarts"] = restarts;
  metrics["restart_kept"] = kept + 1;  // 1-based, as in restart_<i>/
  metrics["steps"] = res.steps;
  metrics["jet_isa"] = models::to_string(models::jet_isa_selected());  // the kernels' rounding (PIRL_JET_ISA)
  // This invocation's rate: its own Adam steps and seconds.
  metrics["steps_per_s"] =
      res.adam_s > 0 ? double(res.steps - std::max<int64_t>(0, res.resumed_from)) / res.adam_s : 0.0;
  // A checkpoint written before the Adam seconds were recorded: train_s lacks the earlier invocations'.
  if (res.adam_s_before < 0) metrics["train_s_lacks_earlier_adam"] = true;
  if (res.polish_steps > 0) {
    metrics["polish"] = {{"iterations", res.polish_steps},
                         {"lbfgs_restarts", res.polish_restarts},
                         {"states", res.polish_states},
                         {"sampling", o.polish_sampling},
                         {"w_rc", features::polish_w_rc(o)},
                         {"project", o.polish_project},
                         {"loss_before", res.polish_before}, {"loss_after", res.history.back()[1]},
                         {"ct_after", res.history.back()[3]}, {"train_s", res.polish_s}};
    if (o.polish_decoder_every > 0) {
      metrics["polish"]["decoder_every"] = o.polish_decoder_every;
      metrics["polish"]["decoder_fits"] = nlohmann::json::array();
      for (const auto& f : res.polish_decoder_rc)
        metrics["polish"]["decoder_fits"].push_back({{"step", int64_t(f[0])}, {"rc_before", f[1]}, {"rc_after", f[2]}});
    }
  }
  if (res.resumed_from >= 0) metrics["resumed_from"] = res.resumed_from;
  if (!res.history.empty()) {
    metrics["final_loss"] = {{"total", res.history.back()[1]}, {"rc", res.history.back()[2]}, {"ct", res.history.back()[3]}};
  }
  metrics["states"] = {{"train", n_train}, {"held_out", n_test}, {"n", n}};
  metrics["loss"] = o.loss;
  metrics["eval_s"] = eval_s;
  metrics["wall_s"] = total.seconds();

  // Closing the loop: both pipelines, compared at the same states.
  std::ostringstream loop_report;
  if (o.pipeline) {
    Stopwatch loop_clock;
    const Eigen::VectorXd lo = L.colwise().minCoeff(), hi = L.colwise().maxCoeff();
    json cmp = json::object();
    // The learned pipeline evaluates the decoder as its cost over the whole
    // box [lo, hi] of the learned features, and the features' image of the
    // state box fills only part of it: off that support a decoder can
    // extrapolate far out of the cost's range (a negative cost makes
    // exp(-V) overflow). Its range at uniform points of the box, against the
    // training costs', is recorded, and a warning is given when it leaves
    // that range by more than the range's width.
    {
      Eigen::MatrixXd B(20000, o.k);
      RandomStream rs(a.seed, 0xB0C5u, 0);
      for (int64_t r = 0; r < B.rows(); ++r)
        for (int i = 0; i < o.k; ++i) B(r, i) = lo[i] + (hi[i] - lo[i]) * rs.uniform();
      const Eigen::VectorXd g = features::decode(best.res.model, B);
      const double cmin = data.c_train.minCoeff(), cmax = data.c_train.maxCoeff(), width = cmax - cmin;
      const double gmin = g.minCoeff(), gmax = g.maxCoeff();
      const bool wild = gmin < cmin - width || gmax > cmax + width;
      cmp["decoder_on_grid_box"] = {{"min", gmin}, {"max", gmax}, {"train_cost_min", cmin}, {"train_cost_max", cmax},
                                    {"leaves_cost_range", wild}};
      if (wild) {
        const std::string w = "the decoder, the learned pipeline's cost, ranges over [" + fmt(gmin, 3) + ", " +
                              fmt(gmax, 3) + "] on the box of the learned features, against [" + fmt(cmin, 3) +
                              ", " + fmt(cmax, 3) +
                              "] for the training costs: off the features' support it extrapolates, and the "
                              "learned pipeline may fail there (metrics.json: pipeline.decoder_on_grid_box)\n";
        log << "features: warning: " << w;
        loop_report << "**Warning:** " << w << "\n";
      }
    }
    loop_report << "## The pipeline on learned features\n\n"
                << "`pirl run` on the learned features (encoder.pt, with its decoder as the cost) and on the analytic "
                   "ones, both evaluated at the same states of the box against the analytic reduction's exact "
                   "solution (`evaluate.states`).\n\n"
                << "| pipeline | Assumption 1 | % error of phi at states, t = " << fmt(cfg.evaluate.test_t.front())
                << " | abs error of V at states | PINN % error on its own grid | MC data % error | train s | run |\n"
                << "|---|---|---|---|---|---|---|---|\n";
    for (bool learned : {true, false}) {
      const std::string name = learned ? "learned" : "analytic";
      const auto cfg_path = dir.file("pipeline_" + name + ".json");
      dir.write_json("pipeline_" + name + ".json", pipeline_config(cfg, learned, enc_path, lo, hi, ro.sample_scale));
      if (!a.quiet) log << "\n=== pipeline on the " << name << " features: pirl run " << cfg_path.string() << "\n";
      const io::ExperimentConfig pc = io::load_config(cfg_path.string());
      a.check_resources(pc);
      const io::RunDir sub(dir.path() / ("pipeline_" + name));
      json m = io::to_json(pipeline::run(pc, a.context(pc), run_options(a, sub)));
      const json& st = m["state_eval"]["test"];
      cmp[name] = {{"config", cfg_path.filename().string()},
                   {"dir", "pipeline_" + name},
                   {"exact", m["exact"]},
                   {"state_eval", m["state_eval"]},
                   {"states_pct_err", st["pct_err"]},
                   {"states_v_abs_err", st["v_abs_err"]},
                   {"test", m["test"]},
                   {"mc_test", m["mc"].contains("test") ? m["mc"]["test"] : json()},
                   {"train_s", m["train_s"]},
                   {"wall_s", m["wall_s"]}};
      loop_report << "| " << name << " | " << (m["exact"].get<bool>() ? "holds" : "fails") << " | "
                  << fmt(st["pct_err"].get<double>(), 3) << " | " << fmt(st["v_abs_err"].get<double>(), 3) << " | "
                  << fmt(m["test"]["pct_err"].get<double>(), 3) << " | "
                  << (m["mc"].contains("test") ? fmt(m["mc"]["test"]["pct_err"].get<double>(), 3) : std::string("-"))
                  << " | " << fmt(m["train_s"].get<double>(), 3) << " | [pipeline_" << name << "](pipeline_" << name
                  << "/report.md) |\n";
    }
    cmp["states_pct_err_ratio"] = cmp["learned"]["states_pct_err"].get<double>() /
                                  std::max(1e-300, cmp["analytic"]["states_pct_err"].get<double>());
    cmp["wall_s"] = loop_clock.seconds();
    metrics["pipeline"] = cmp;
    metrics["wall_s"] = total.seconds();
    loop_report << "\nThe learned pipeline's own grid error is against the finite-difference solution of its fitted "
                   "reduced model; the state errors of both are against the same ground truth.\n\n";
  }

  json reduced = io::to_json(red.model);
  reduced["cost"] = "the decoder of encoder.pt (its decode method), r(xi) learned from c(x)";
  dir.write_json("reduced_model.json", reduced);

  // loss_history.csv and a sample of the held-out states.
  dir.write_text("loss_history.csv", loss_history_csv(res.history));
  const int64_t shown = std::min<int64_t>(n_test, 2000);
  {
    std::ostringstream s;
    s << std::setprecision(10);
    for (int j = 0; j < n; ++j) s << "x_" << j + 1 << ",";
    for (int i = 0; i < data.xi_test.cols(); ++i) s << "xi_" << i + 1 << ",";
    for (int i = 0; i < o.k; ++i) s << "xi_hat_" << i + 1 << ",";
    s << "c,r_hat\n";
    for (int64_t r = 0; r < shown; ++r) {
      for (int j = 0; j < n; ++j) s << data.test(r, j) << ",";
      for (int i = 0; i < data.xi_test.cols(); ++i) s << data.xi_test(r, i) << ",";
      for (int i = 0; i < o.k; ++i) s << L(r, i) << ",";
      s << data.c_test[r] << "," << rhat[r] << "\n";
    }
    dir.write_text("features.csv", s.str());
  }

  // Plots: each analytic feature against its best affine reconstruction from
  // ξ̂; r̂ against c; the losses.
  {
    Eigen::MatrixXd D(n_test, o.k + 1);
    D.leftCols(o.k) = L;
    D.col(o.k).setOnes();
    Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(D);
    io::PlotSpec p;
    p.title = cfg.name + ": analytic features vs the best affine map of the learned ones (held-out states)";
    p.xlabel = "analytic xi_i";
    p.ylabel = "affine map of learned xi_hat";
    for (int i = 0; i < data.xi_test.cols(); ++i) {
      Eigen::VectorXd fit = D * qr.solve(Eigen::VectorXd(data.xi_test.col(i)));
      io::Series s;
      s.title = "xi_" + std::to_string(i + 1) + " (" + fmt(rep.per_feature_pct[size_t(i)], 3) + "%)";
      s.style = "points pt 7 ps 0.4";
      for (int64_t r = 0; r < shown; ++r) {
        s.x.push_back(data.xi_test(r, i));
        s.y.push_back(fit[r]);
      }
      p.series.push_back(s);
    }
    io::render_png(p, dir.file("features_scatter.png"));
    io::PlotSpec q;
    q.title = cfg.name + ": reconstructed cost r_hat(xi_hat) vs c(x) (" + fmt(rec, 3) + "%)";
    q.xlabel = "c(x)";
    q.ylabel = "r_hat(p_theta(x))";
    io::Series s;
    s.title = "held-out states";
    s.style = "points pt 7 ps 0.4";
    for (int64_t r = 0; r < shown; ++r) {
      s.x.push_back(data.c_test[r]);
      s.y.push_back(rhat[r]);
    }
    q.series.push_back(s);
    io::render_png(q, dir.file("reconstruction.png"));
    io::PlotSpec h;
    h.title = cfg.name + ": autoencoder losses";
    h.xlabel = "step";
    h.ylabel = "loss";
    h.logy = true;
    const char* names[] = {"total", "L_RC", "L_CT"};
    for (int c = 0; c < 3; ++c) {
      io::Series t;
      t.title = names[c];
      for (const auto& e : res.history)
        if (e[size_t(c + 1)] > 0) {
          t.x.push_back(e[0]);
          t.y.push_back(e[size_t(c + 1)]);
        }
      if (!t.x.empty()) h.series.push_back(t);
    }
    io::render_png(h, dir.file("loss.png"));
  }

  {
    std::ostringstream restart_table;
    if (o.restarts > 1) {
      restart_table << "Restarts (kept: the smallest Assumption-1 spread; the representation error needs the analytic "
                       "features and is not used to choose"
                    << (o.refit_steps > 0 ? "; the decoder refit is the kept restart's only, and the reconstruction "
                                            "errors here are from before it"
                                          : "")
                    << "):\n\n"
                    << "| restart | seed | Assumption-1 spread | reconstruction error % | representation error % | "
                       "train s |\n|---|---|---|---|---|---|\n";
      for (size_t i = 0; i < restarts.size(); ++i) {
        const auto& x = restarts[i];
        restart_table << "| " << i + 1 << (int64_t(i) == kept ? " (kept)" : "") << " | " << x["seed"].get<uint64_t>()
                      << " | " << (x["assumption1_spread"].is_number() ? fmt(x["assumption1_spread"].get<double>(), 3) : std::string("reduce check failed")) << " | "
                      << fmt(x["reconstruction_err_pct"].get<double>(), 3) << " | "
                      << fmt(x["representation_err_pct"].get<double>(), 3) << " | "
                      << fmt(x["train_s"].get<double>(), 3) << " |\n";
      }
      restart_table << "\n";
    }
    std::ostringstream polish_line;
    if (res.polish_steps > 0)
      polish_line << "- Polish: " << res.polish_steps << " L-BFGS iterations on "
                  << res.polish_states << (o.polish_sampling == "sobol" ? " scrambled Sobol" : "")
                  << " states (tangential L_CT, w_RC " << fmt(features::polish_w_rc(o), 3)
                  << (o.polish_project ? ", the decoder's output layer projected" : "") << "): loss "
                  << fmt(res.polish_before, 3) << " -> " << fmt(res.history.back()[1], 3) << " in " << fmt(res.polish_s, 3)
                  << " s\n";
    if (!res.polish_decoder_rc.empty())
      polish_line << "- Decoder fits in the polish: " << res.polish_decoder_rc.size() << " (every "
                  << o.polish_decoder_every << " iterations, " << o.polish_decoder_steps
                  << " L-BFGS iterations each); L_RC " << fmt(res.polish_decoder_rc.front()[1], 3) << " -> "
                  << fmt(res.polish_decoder_rc.front()[2], 3) << " at the first, " << fmt(res.polish_decoder_rc.back()[1], 3)
                  << " -> " << fmt(res.polish_decoder_rc.back()[2], 3) << " at the last\n";
    if (o.refit_steps > 0)
      polish_line << "- Decoder refit: " << best.refit.steps << " " << o.refit_optimizer << " steps: L_RC "
                  << fmt(best.refit.rc_before, 3) << " -> " << fmt(best.refit.rc_after, 3) << " in "
                  << fmt(best.refit.train_s, 3) << " s\n";
    std::ostringstream r;
    r << "# " << cfg.name << ": learned features\n\n"
      << "Machine: " << cpu_model_name() << ", " << std::thread::hardware_concurrency() << " cores. Date: " << today_utc() << ".\n\n"
      << "- System: " << sde.describe() << "; analytic features: " << truth->describe() << "\n"
      << "- Autoencoder: encoder " << json(o.encoder).dump() << " -> k = " << o.k << ", decoder "
      << json(o.decoder).dump() << ", " << o.activation << "; loss w_RC = " << o.w_rc << ", w_CT = " << o.w_ct
      << " (" << o.loss << ")\n"
      << "- States: " << n_train << " training, " << n_test << " held-out; " << res.steps << " Adam steps of batch "
      << o.batch << " in " << fmt(res.train_s - res.polish_s, 3) << " s\n"
      << polish_line.str() << "\n"
      << "| measure | value |\n|---|---|\n"
      << "| representation error (best affine map of learned to analytic features) | " << fmt(rep.pct) << "% |\n"
      << "| reconstruction error of c(x) | " << fmt(rec) << "% |\n"
      << "| Assumption-1 spread on the learned features (reduce machinery) | " << fmt(spread, 3) << " |\n"
      << "| cross-diffusion of the learned features | " << fmt(red.model.cross_diffusion, 3) << " |\n\n"
      << restart_table.str() << loop_report.str()
      << "![features](features_scatter.png)\n\n![reconstruction](reconstruction.png)\n\n![loss](loss.png)\n\n"
      << "`encoder.pt` is the feature map: `torch.jit.load(\"encoder.pt\")(x)` gives xi_hat, `.decode(xi)` the "
         "cost; a config uses it as `\"features\": {\"type\": \"torchscript\", \"path\": \"encoder.pt\", \"k\": "
      << o.k << "}`.\n";
    dir.write_text("report.md", r.str());
  }
  dir.write_json("metrics.json", metrics);
  std::cout << "representation error " << fmt(rep.pct) << "%, reconstruction error " << fmt(rec)
            << "%, Assumption-1 spread " << fmt(spread, 3) << " (train " << fmt(train_total, 3) << " s"
            << (o.restarts > 1 ? ", restart " + std::to_string(kept + 1) + " of " + std::to_string(o.restarts) + " kept" : "")
            << ")\nwrote "
            << dir.path().string() << "/{encoder.pt,metrics.json,report.md,...}\n";
  return metrics;
}

// A point of a sweep that an earlier invocation finished: its metrics.json,
// when its folder holds one written for this very point (the same resolved
// config and seed); null when it has none. A finished run of another config
// is an input error: it would be neither kept nor overwritten silently.
json finished_point(const io::SweepPoint& p, const std::filesystem::path& sub, uint64_t seed) {
  const auto metrics = sub / "metrics.json", config = sub / "config.resolved.json";
  if (!std::filesystem::exists(metrics)) return json();
  json had = std::filesystem::exists(config) ? io::read_json_file(config.string()) : json::object();
  const json run = had.value("run", json::object());
  had.erase("run");
  std::string differs;
  if (run.value("seed", uint64_t(0)) != seed) differs = "the seed (" + run.value("seed", json()).dump() + ")";
  for (auto it = p.config.resolved.begin(); differs.empty() && it != p.config.resolved.end(); ++it)
    if (!had.contains(it.key()) || had[it.key()] != it.value()) differs = "its " + it.key() + " section";
  for (auto it = had.begin(); differs.empty() && it != had.end(); ++it)
    if (!p.config.resolved.contains(it.key())) differs = "its " + it.key() + " section";
  if (!differs.empty())
    throw InputError("--resume: " + sub.string() + " holds a finished run that is not sweep point " + p.label +
                     " (it differs in " + differs + "); remove that folder or choose another --out");
  return io::read_json_file(metrics.string());
}

// A sweep (the paper's architecture tables: autoencoder.encoder over widths):
// one run per point in dir/<point>/, the same seed for each, then sweep.csv,
// metrics.json (points[*]) and report.md comparing them. `only` (0-based,
// from --points) runs those points and writes no comparison; --resume keeps
// the finished points, continues an interrupted one from its checkpoint and
// runs the rest, so points run in parallel processes are gathered by one
// last invocation with --resume.
void learn_features_sweep(const CommandArgs& a, const io::Experiment& ex, const io::RunDir& dir, bool resume,
                          const std::set<size_t>& only) {
  Stopwatch total;
  dir.write_resolved_config(ex.base.resolved, a.command, a.seed, a.threads);
  // The measures compared across points: each point's metrics.json value, one
  // column of sweep.csv and of report.md each.
  static const char* const kMeasures[] = {"representation_err_pct", "reconstruction_err_pct", "assumption1_spread",
                                          "train_s"};
  json points = json::array();
  std::string csv = "point";
  for (const auto& ax : ex.axes) csv += "," + ax.key;
  for (const char* key : kMeasures) csv += std::string(",") + key;
  csv += "\n";
  std::ostream& log = a.log ? *a.log : std::cerr;
  int kept = 0;
  double points_wall = 0;
  for (size_t i = 0; i < ex.points.size(); ++i) {
    if (!only.empty() && !only.count(i)) continue;
    const auto& p = ex.points[i];
    const auto sub = dir.path() / p.slug;
    json m = resume ? finished_point(p, sub, a.seed) : json();
    const std::string head = "=== features sweep point " + std::to_string(i + 1) + "/" + std::to_string(ex.points.size());
    if (!m.is_null()) {
      ++kept;
      if (!a.quiet) log << "\n" << head << ": " << p.label << ": finished earlier, kept (" << sub.string() << ")\n";
    } else {
      const bool cont = resume && has_features_checkpoint(p.config.autoencoder, sub);
      if (!a.quiet) log << "\n" << head << ": " << p.label << (cont ? " (resumed from its checkpoint)" : "") << "\n";
      m = learn_features(a, p.config, io::RunDir(sub), cont);
    }
    points_wall += m["wall_s"].get<double>();
    json point = {{"label", p.label}, {"dir", p.slug}, {"values", json::object()}, {"wall_s", m["wall_s"]}};
    if (!p.with.empty()) {
      point["with"] = json::object();
      for (const auto& [k, v] : p.with) point["with"][k] = v;
    }
    csv += p.slug;
    for (const auto& [k, v] : p.assignment) {
      point["values"][k] = v;
      csv += ",\"" + (v.is_string() ? v.get<std::string>() : v.dump()) + "\"";
    }
    for (const char* key : kMeasures) {
      point[key] = m[key];
      csv += "," + fmt(m[key].get<double>(), 8);
    }
    csv += "\n";
    points.push_back(point);
  }
  if (!only.empty()) {
    std::cout << "features sweep " << ex.base.name << ": ran " << points.size() << " of " << ex.points.size()
              << " points, " << format_duration(total.seconds()) << "\nwrote " << dir.path().string()
              << "/<point>/; gather every point with --resume\n";
    return;
  }
  dir.write_text("sweep.csv", csv);
  json axes = json::array();
  for (const auto& ax : ex.axes) axes.push_back({{"key", ax.key}, {"values", ax.values}});
  // wall_s: the points' own wall times summed (what one invocation running
  // them in turn takes), kept points included.
  json metrics = {{"name", ex.base.name}, {"scale", ex.scale},         {"sweep", axes},
                  {"points", points},     {"wall_s", points_wall},     {"invocation_wall_s", total.seconds()},
                  {"kept_points", kept}};
  std::ostringstream r;
  r << "# " << ex.base.name << ": feature-learning sweep\n\n"
    << "Generated by `pirl features " << ex.base.source << "` on " << today_utc() << ", " << cpu_model_name()
    << ", seed " << a.seed << " for every point, scale `" << ex.scale << "`. Wall time "
    << format_duration(points_wall) << " (the points' own, summed)";
  if (kept > 0)
    r << "; " << kept << " of the " << points.size() << " points were run by earlier invocations and kept (--resume)";
  r << ".\n\n"
    << "| point | representation error % | reconstruction error % | Assumption-1 spread | train s | run |\n"
    << "|---|---|---|---|---|---|\n";
  for (const auto& p : points) {
    r << "| " << p["label"].get<std::string>() << " | ";
    for (const char* key : kMeasures) r << fmt(p[key].get<double>(), 3) << " | ";
    r << "[" << p["dir"].get<std::string>() << "](" << p["dir"].get<std::string>() << "/report.md) |\n";
  }
  bool any_with = false;
  for (const auto& p : points) any_with |= p.contains("with");
  if (any_with) {
    r << "\nSettings bound to a swept value (the `with` of its entry in the sweep):\n\n";
    for (const auto& p : points)
      if (p.contains("with")) {
        r << "- " << p["label"].get<std::string>() << ":";
        for (auto it = p["with"].begin(); it != p["with"].end(); ++it)
          r << " `" << it.key() << "=" << (it.value().is_string() ? it.value().get<std::string>() : it.value().dump())
            << "`";
        r << "\n";
      }
  }
  dir.write_text("report.md", r.str());
  dir.write_json("metrics.json", metrics);
  std::cout << "features sweep " << ex.base.name << ": " << points.size() << " points, "
            << format_duration(total.seconds()) << (kept > 0 ? " (" + std::to_string(kept) + " kept)" : "")
            << "\nwrote " << dir.path().string() << "/{sweep.csv,metrics.json,report.md,<point>/}\n";
}

}  // namespace

int run_features(const CommandArgs& a) {
  io::Experiment ex = a.load_experiment();
  const bool resume = a.parsed && a.parsed->count("resume") > 0;
  std::set<size_t> only;
  if (a.parsed && a.parsed->count("points")) {
    if (!ex.is_sweep()) throw_input("--points", "selects points of a sweep, and this config is not a sweep");
    for (int k : (*a.parsed)["points"].as<std::vector<int>>()) {
      if (k < 1 || size_t(k) > ex.points.size())
        throw_input("--points", "no point " + std::to_string(k) + " (the sweep has points 1 to " +
                                    std::to_string(ex.points.size()) + ")");
      only.insert(size_t(k - 1));
    }
  }
  if (ex.is_sweep()) {
    for (size_t i = 0; i < ex.points.size(); ++i)  // every point must fit before the first starts
      if (only.empty() || only.count(i)) a.check_resources(ex.points[i].config);
    learn_features_sweep(a, ex, a.run_dir(ex.base), resume, only);
    return 0;
  }
  a.check_resources(ex.base);
  learn_features(a, ex.base, a.run_dir(ex.base), resume);
  return 0;
}

}  // namespace pirl::app
