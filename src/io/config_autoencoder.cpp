// Parser for the `autoencoder` section (feature learning, `pirl features`).
#include <cmath>

#include "core/error.hpp"
#include "io/config.hpp"
#include "models/jet_support.hpp"

namespace pirl::io {

namespace {

std::vector<int64_t> widths(ObjectReader& r, const std::string& key, const std::vector<int64_t>& def) {
  auto v = r.integers(key, std::vector<long long>(def.begin(), def.end()));
  if (v.empty()) throw_input(r.path_of(key), "expected at least one hidden layer width, e.g. [16]");
  for (size_t i = 0; i < v.size(); ++i)
    if (v[i] < 1 || v[i] > 4096)
      throw_input(r.path_of(key) + "[" + std::to_string(i) + "]",
                  "expected a layer width in [1, 4096], got " + std::to_string(v[i]));
  return std::vector<int64_t>(v.begin(), v.end());
}

}  // namespace

std::vector<double> box_bound(ObjectReader& r, const std::string& key, int n, double def) {
  std::vector<double> v;
  if (r.has(key) && r.raw(key).is_number()) {
    v = {as_number(r.raw(key), r.path_of(key))};
    r.record(key, r.raw(key));
  } else {
    v = r.numbers(key, {def});
  }
  if (v.size() == 1) v.assign(size_t(n), v[0]);
  if (int(v.size()) != n)
    throw_input(r.path_of(key), "expected 1 or system.dim = " + std::to_string(n) + " numbers, got " +
                                    std::to_string(v.size()));
  return v;
}

void parse_autoencoder(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.autoencoder;
  const int n = cfg.n();
  o.k = r.integer_in("k", cfg.k(), 1, 64);
  o.encoder = widths(r, "encoder", o.encoder);
  o.decoder = widths(r, "decoder", o.decoder);
  o.activation = r.choice("activation", o.activation);
  o.loss = r.choice("loss", o.loss);
  o.w_rc = r.nonnegative("w_rc", o.w_rc);
  o.w_ct = r.nonnegative("w_ct", o.w_ct);
  o.w_cross = r.nonnegative("w_cross", o.w_cross);
  o.w_unit = r.nonnegative("w_unit", o.w_unit);
  o.w_split = r.nonnegative("w_split", o.w_split);
  o.drift_norm = r.choice("drift_norm", o.drift_norm);
  o.ct_warmup = r.nonnegative("ct_warmup", o.ct_warmup);
  if (o.ct_warmup > 1) throw_input(r.path_of("ct_warmup"), "expected a fraction of the steps in [0, 1], got " + show(o.ct_warmup));
  if (o.w_rc == 0) throw_input(r.path_of("w_rc"), "w_rc = 0 leaves nothing to identify the features with");
  o.lower = box_bound(r, "lower", n, 0.0);
  o.upper = box_bound(r, "upper", n, 1.0);
  for (int j = 0; j < n; ++j)
    if (!(o.upper[size_t(j)] > o.lower[size_t(j)]))
      throw_input(r.path_of("upper"), "coordinate " + std::to_string(j) + ": upper = " + show(o.upper[size_t(j)]) + " must exceed lower = " + show(o.lower[size_t(j)]));
  o.grid_step = r.nonnegative("grid_step", o.grid_step);
  o.samples = r.integer_in("samples", o.samples, 16, 1LL << 26);
  if (o.grid_step > 0) {
    const double states = features::grid_state_count(o);
    if (states > double(1LL << 26))
      throw_input(r.path_of("grid_step"), "the grid has " + show(states) + " states (more than 2^26); raise grid_step "
                                          "or sample the box with autoencoder.samples (grid_step = 0)");
    if (states < 16) throw_input(r.path_of("grid_step"), "the grid has fewer than 16 states; lower grid_step");
  }
  o.held_out = r.nonnegative("held_out", o.held_out);
  if (!(o.held_out > 0 && o.held_out < 1)) throw_input(r.path_of("held_out"), "expected a fraction in (0, 1), got " + show(o.held_out));
  o.eval_states = r.integer_in("eval_states", o.eval_states, 16, 1LL << 26);
  o.epochs = r.integer_in("epochs", o.epochs, 1, 1LL << 24);
  o.iterations = r.integer_in("iterations", o.iterations, 1, 1LL << 24);
  o.batch = r.integer_in("batch", o.batch, 2, 1LL << 22);
  o.lr = r.positive("lr", o.lr);
  o.lr_final = r.positive("lr_final", o.lr);
  o.refresh = r.integer_in("refresh", o.refresh, 1, 1LL << 24);
  o.eps_fraction = r.positive("eps_fraction", o.eps_fraction);
  o.dtype = r.choice("dtype", o.dtype);
  o.derivatives = r.choice("derivatives", o.derivatives);
  if (o.derivatives == models::Derivatives::jet) {
    std::string why;
    if (!models::jet3_supports(o.activation, n, &why))
      throw_input(r.path_of("derivatives"), "\"jet\" does not support this encoder (" + why +
                                                "); use \"autograd\" or \"auto\"");
  }
  o.restarts = r.integer_in("restarts", o.restarts, 1, 1000);
  o.reduce_levels = r.integer_in("reduce_levels", o.reduce_levels, 2, 1000);
  o.reduce_scale = r.positive("reduce_scale", o.reduce_scale);
  o.polish_steps = r.integer_in("polish_steps", o.polish_steps, 0, 1LL << 24);
  o.polish_states = r.integer_in("polish_states", o.polish_states, 16, 1LL << 26);
  o.polish_sampling = r.choice("polish_sampling", o.polish_sampling);
  if (r.has("polish_w_rc")) {
    o.polish_w_rc = r.nonnegative("polish_w_rc", o.polish_w_rc);
    if (o.polish_w_rc == 0)
      throw_input(r.path_of("polish_w_rc"), "polish_w_rc = 0 leaves nothing to keep the features on the cost");
  }
  if (r.has("polish_dtype")) o.polish_dtype = r.choice("polish_dtype", o.dtype);
  o.polish_decoder_every = r.integer_in("polish_decoder_every", o.polish_decoder_every, 0, 1LL << 24);
  o.polish_project = r.boolean("polish_project", o.polish_project);
  if (o.polish_project && o.polish_decoder_every > 0)
    throw_input(r.path_of("polish_project"),
                "a projected polish solves the decoder's output layer at every evaluation and moves its hidden "
                "layers with the encoder, so it takes no decoder fits: drop polish_decoder_every or the projection");
  o.polish_decoder_steps = r.integer_in("polish_decoder_steps", o.polish_decoder_steps, 1, 1LL << 24);
  o.polish_decoder_starts = r.integer_in("polish_decoder_starts", o.polish_decoder_starts, 1, 1000);
  o.refit_steps = r.integer_in("refit_steps", o.refit_steps, 0, 1LL << 24);
  o.refit_lr = r.positive("refit_lr", o.refit_lr);
  o.refit_optimizer = r.choice("refit_optimizer", o.refit_optimizer);
  o.refit_states = r.integer_in("refit_states", o.refit_states, 16, 1LL << 26);
  o.refit_starts = r.integer_in("refit_starts", o.refit_starts, 1, 1000);
  o.refit_jitter = r.nonnegative("refit_jitter", o.refit_jitter);
  if (o.refit_starts > 1 && !o.refit_by_lbfgs())
    throw_input(r.path_of("refit_starts"),
                "several starts are for the L-BFGS refit (refit_optimizer \"lbfgs\" or \"varpro\")");
  o.pipeline = r.boolean("pipeline", o.pipeline);
  if (o.pipeline && cfg.problem.kind != reduction::ProblemKind::value)
    throw_input(r.path_of("pipeline"), "the learned cost (the decoder) serves value problems; a safety problem's "
                                       "barrier is not learned");
  if (o.pipeline && cfg.evaluate.test_t.empty())
    throw_input(r.path_of("pipeline"), "the pipelines are compared at the test slices: give evaluate.test_t");
}

}  // namespace pirl::io
