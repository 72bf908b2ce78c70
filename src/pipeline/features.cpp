#include "pipeline/features.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>

#include "core/device.hpp"
#include "core/error.hpp"
#include "core/format.hpp"
#include "core/rng.hpp"
#include "core/rng_streams.hpp"
#include "core/timer.hpp"
#include "features/learn.hpp"
#include "io/features_report.hpp"
#include "models/jet.hpp"
#include "pipeline/features_loop.hpp"
#include "systems/cost.hpp"
#include "systems/features.hpp"
#include "systems/sde.hpp"

namespace pirl::pipeline {

namespace {

using json = nlohmann::json;

// The training states: the box's grid, or uniform draws.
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
  RandomStream rng(seed, streams::kFeatureStates);
  for (int64_t r = 0; r < o.samples; ++r)
    for (int j = 0; j < n; ++j) X(r, j) = o.lower[size_t(j)] + (o.upper[size_t(j)] - o.lower[size_t(j)]) * rng.uniform();
  return X;
}

// Each restart trains in a folder of its own (the run folder itself when
// there is one) and keeps its checkpoints there.
std::filesystem::path restart_folder(const features::FeaturesOptions& o, const std::filesystem::path& dir, int64_t r) {
  return o.restarts == 1 ? dir : dir / ("restart_" + std::to_string(r + 1));
}

bool has_checkpoint(const std::filesystem::path& d) {
  return std::filesystem::exists(d / "checkpoint.pt") || std::filesystem::exists(d / "checkpoint.prev.pt");
}

// The box's states with their costs (and analytic features), split into
// training and held-out by a seeded permutation; the polish's own states.
features::FeaturesData feature_data(const io::ExperimentConfig& cfg, const systems::FeatureMap& truth,
                                    const systems::FeatureCost& cost, uint64_t seed, io::FeaturesSummary& s) {
  const auto& o = cfg.autoencoder;
  const int n = cfg.n();
  Eigen::MatrixXd X = box_states(o, n, seed);
  const int64_t N = X.rows();
  const std::vector<int64_t> perm = shuffled_indices(N, seed, streams::kHeldOutSplit);
  const int64_t n_test_all = std::max<int64_t>(2, int64_t(std::round(o.held_out * double(N))));
  const int64_t n_test = std::min(n_test_all, o.eval_states), n_train = N - n_test_all;
  if (n_train < 2) throw_input("autoencoder.held_out", "leaves fewer than 2 training states");
  features::FeaturesData data;
  data.train.resize(n_train, n);
  data.c_train.resize(n_train);
  data.test.resize(n_test, n);
  data.c_test.resize(n_test);
  data.xi_test.resize(n_test, truth.output_dim());
  auto c_of = [&](const Eigen::VectorXd& x) {
    Eigen::VectorXd xi = truth.value(x);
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
  if (o.polish_steps > 0 && o.polish_sampling == features::PolishSampling::sobol) {  // one set for every restart, from --seed
    data.polish = features::sobol_box_states(o, n, o.polish_states, seed);
    data.c_polish.resize(data.polish.rows());
    for (int64_t r = 0; r < data.polish.rows(); ++r) data.c_polish[r] = c_of(data.polish.row(r).transpose()).first;
  }
  s.n_train = n_train;
  s.n_test = n_test;
  return data;
}

// Held-out measures of one trained model, through its exported TorchScript
// file (the object a config would load): the representation and
// reconstruction errors, and Assumption 1 by the reduce machinery.
class RestartEvaluator {
 public:
  RestartEvaluator(const io::ExperimentConfig& cfg, const systems::Sde& sde, const features::FeaturesData& data,
                   std::filesystem::path encoder, const RunContext& ctx)
      : cfg_(cfg), o_(cfg.autoencoder), sde_(sde), data_(data), enc_path_(std::move(encoder)), ctx_(ctx) {
    const int n = cfg.n();
    ro_ = cfg.reduction;
    ro_.method = reduction::ReductionOptions::Method::autograd;
    double half = 0.0;
    for (int j = 0; j < n; ++j) half += 0.5 * (o_.upper[size_t(j)] - o_.lower[size_t(j)]) / n;
    ro_.sample_scale = o_.reduce_scale * half;
    placeholder_.kind = systems::CostSpec::Kind::quadratic;  // the learned cost is the decoder; reduce only carries it along
    placeholder_.weights = Eigen::VectorXd::Zero(o_.k);
  }
  const reduction::ReductionOptions& reduction_options() const { return ro_; }
  const std::filesystem::path& encoder_path() const { return enc_path_; }

  // encoder.pt, with the range of ξ̂ over the held-out states: the decoder's
  // domain as a cost.
  void export_encoder(io::FeaturesRestart& c) const {
    const Eigen::VectorXd lo = c.L.colwise().minCoeff(), hi = c.L.colwise().maxCoeff();
    models::export_encoder_torchscript(c.res.model, enc_path_.string(), {lo.data(), lo.data() + lo.size()},
                                       {hi.data(), hi.data() + hi.size()});  // written under a temporary name and renamed
  }

  // The decoder refit (autoencoder.refit_steps), of the kept restart only:
  // it fits the decoder alone, so it changes neither the features nor their
  // Assumption-1 spread, by which the restarts are ranked.
  void refit(io::FeaturesRestart& c) const {
    c.refit = features::refit_decoder(c.res.model, o_, data_, ctx_);
    *ctx_.log << "features: decoder refit, " << c.refit.steps << " steps: L_RC " << format_number(c.refit.rc_before, 3)
              << " -> " << format_number(c.refit.rc_after, 3) << " (" << format_number(c.refit.train_s, 3) << " s)\n";
    reconstruct(c);
    export_encoder(c);
  }

  void evaluate(io::FeaturesRestart& c) const {
    c.L = features::encode(c.res.model, data_.test);
    export_encoder(c);
    reconstruct(c);
    c.rep = features::representation_error(c.L, data_.xi_test);
    systems::TorchScriptFeatures learned(enc_path_.string(), cfg_.n(), int(o_.k), "encoder.pt", run_device(ctx_));
    std::vector<std::vector<double>> levels(size_t(o_.k));
    for (int i = 0; i < o_.k; ++i) {
      std::vector<double> v(c.L.col(i).data(), c.L.col(i).data() + c.L.rows());
      std::sort(v.begin(), v.end());
      for (int64_t l = 0; l < o_.reduce_levels; ++l) {
        const double q = 0.1 + 0.8 * double(l) / double(o_.reduce_levels - 1);
        levels[size_t(i)].push_back(v[size_t(std::min<double>(double(v.size() - 1), q * double(v.size() - 1)))]);
      }
    }
    // A restart whose features the reduce machinery cannot sample (a level
    // set the lift does not reach) is ranked last, not fatal: another may do.
    try {
      c.red = reduction::reduce(sde_, learned, systems::FeatureCost(placeholder_), cfg_.problem.kind, levels, ro_, ctx_);
      c.spread = 0.0;
      for (const auto& f : c.red.features) c.spread = std::max({c.spread, f.spread_a, f.spread_drift});
    } catch (const RuntimeFailure& e) {
      c.reduce_error = e.what();
      c.spread = std::numeric_limits<double>::infinity();
      *ctx_.log << "features: the reduce check failed on these features: " << c.reduce_error << "\n";
    }
  }

 private:
  // The decoder's reconstruction of the held-out costs from their features c.L.
  void reconstruct(io::FeaturesRestart& c) const {
    c.rhat = features::decode(c.res.model, c.L);
    c.rec = features::reconstruction_error_pct(c.rhat, data_.c_test);
  }

  const io::ExperimentConfig& cfg_;
  const features::FeaturesOptions& o_;
  const systems::Sde& sde_;
  const features::FeaturesData& data_;
  std::filesystem::path enc_path_;
  const RunContext& ctx_;
  reduction::ReductionOptions ro_;
  systems::CostSpec placeholder_;
};

// Interrupted in the training or after it (the evaluation, the refit): the
// checkpoint written at the training's end serves the resume.
template <class Step>
void resumable(const FeaturesRunOptions& opt, const char* note, const Step& step) {
  try {
    step();
  } catch (const Interrupted& e) {
    throw Interrupted(e.signal(), std::string(e.what()) + note + "\nresume with: " + opt.resume_hint);
  }
}
const char* const kAfterTraining =
    "; the checkpoint holds the trained encoder, so --resume redoes only the refit and the evaluation";

// Training, once per restart; the smallest Assumption-1 spread is kept, its
// decoder refitted, and encoder.pt left holding it.
void run_restarts(const io::ExperimentConfig& cfg, const systems::Sde& sde, const features::FeaturesData& data,
                  const RestartEvaluator& ev, const io::RunDir& dir, const RunContext& ctx,
                  const FeaturesRunOptions& opt, io::FeaturesSummary& s) {
  const auto& o = cfg.autoencoder;
  std::ostream& log = *ctx.log;
  int64_t kept = -1;
  for (int64_t r = 0; r < o.restarts; ++r) {
    io::FeaturesRestart c;
    c.seed = ctx.seed + uint64_t(r);  // restart i (1-based) trains with seed + i - 1
    RunContext rctx = ctx;
    rctx.seed = c.seed;
    const auto rdir = restart_folder(o, dir.path(), r);
    if (o.restarts > 1) {
      std::filesystem::create_directories(rdir);
      log << "features: restart " << r + 1 << "/" << o.restarts << " (seed " << c.seed << ")\n";
    }
    resumable(opt, "", [&] {
      c.res = features::train_features(sde, o, data, rctx, {rdir, opt.resume && has_checkpoint(rdir), 100});
    });
    Stopwatch eval_clock;
    resumable(opt, kAfterTraining, [&] { ev.evaluate(c); });
    s.eval_s += eval_clock.seconds();
    s.train_s += c.res.train_s;
    s.restarts.push_back({c.seed, c.spread, c.rec, c.rep.pct, c.res.train_s, c.reduce_error, std::nullopt});
    if (o.restarts > 1)
      log << "features: restart " << r + 1 << ": Assumption-1 spread " << format_number(c.spread, 3) << ", reconstruction "
          << format_number(c.rec, 3) << "%" << (o.refit_steps > 0 ? " (before the refit)" : "") << "\n";
    if (kept < 0 || c.spread < s.best.spread) {
      s.best = std::move(c);
      kept = r;
    }
  }
  s.kept = kept;
  if (!s.best.reduce_error.empty()) {
    dir.write_text("loss_history.csv", io::loss_history_csv(s.best.res.history));
    throw RuntimeFailure("features: the reduce check failed on the learned features of every restart (" +
                         s.best.reduce_error + "); the first restart's losses are in " +
                         dir.file("loss_history.csv").string());
  }
  // encoder.pt holds the last evaluated restart's network; the kept one's,
  // refitted (which exports it again), or as it is if it was another.
  if (o.refit_steps > 0) {
    Stopwatch refit_clock;
    resumable(opt, kAfterTraining, [&] { ev.refit(s.best); });
    s.eval_s += refit_clock.seconds();
    s.restarts[size_t(kept)].rec_after_refit = s.best.rec;
  } else if (kept != o.restarts - 1) {
    ev.export_encoder(s.best);
  }
}

}  // namespace

bool has_features_checkpoint(const features::FeaturesOptions& o, const std::filesystem::path& dir) {
  return has_checkpoint(restart_folder(o, dir, 0));
}

io::FeaturesSummary learn_features(const io::ExperimentConfig& cfg, const io::RunDir& dir, const RunContext& ctx,
                                   const FeaturesRunOptions& opt) {
  Stopwatch total;
  const auto& o = cfg.autoencoder;
  std::ostream& log = *ctx.log;
  const int n = cfg.n();
  const bool safety = cfg.problem.kind == reduction::ProblemKind::safety;
  const systems::Sde sde = systems::Sde::from_options(cfg.system, safety);
  const auto truth = systems::make_features(cfg.features, n, run_device(ctx));
  const systems::FeatureCost cost(cfg.cost);
  if (opt.resume && !has_features_checkpoint(o, dir.path()))
    throw InputError("--resume: no checkpoint in " + restart_folder(o, dir.path(), 0).string() + ": nothing to resume");

  io::FeaturesSummary s;
  s.name = cfg.name;
  s.options = o;
  s.n = n;
  s.system = sde.describe();
  s.analytic_features = truth->describe();
  const features::FeaturesData data = feature_data(cfg, *truth, cost, ctx.seed, s);
  log << "features: " << s.n_train << " training and " << s.n_test << " held-out states in " << n
      << " dimensions; encoder " << json(o.encoder).dump() << " -> k = " << o.k << ", decoder "
      << json(o.decoder).dump() << ", loss " << enum_name(o.loss) << "\n";
  const RestartEvaluator ev(cfg, sde, data, dir.file("encoder.pt"), ctx);
  dir.write_resolved_config(cfg.resolved, opt.command, ctx.seed, ctx.threads);
  run_restarts(cfg, sde, data, ev, dir, ctx, opt, s);
  s.test = data.test;
  s.xi_test = data.xi_test;
  s.c_test = data.c_test;
  s.tolerance = ev.reduction_options().tolerance;
  s.jet_isa = models::to_string(models::jet_isa_selected());
  s.wall_s = total.seconds();
  if (o.pipeline) {
    LoopInputs in{cfg, data, ev.encoder_path(), ev.reduction_options().sample_scale};
    s.loop = closing_loop(in, s.best, dir, ctx, opt);
    s.wall_s = total.seconds();
  }
  io::write_features_records(dir, s);
  dir.write_json("metrics.json", io::to_json(s));
  return s;
}

}  // namespace pirl::pipeline
