// Parsers for the simulate, reference and train sections.
#include "core/error.hpp"
#include "io/config.hpp"

namespace pirl::io {

void parse_simulate(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.simulate;
  std::string mode = r.choice("mode", "reduced", {"reduced", "full"});
  o.mode = mode == "reduced" ? sampling::SimulateOptions::Mode::reduced : sampling::SimulateOptions::Mode::full;
  o.paths = r.integer_in("paths", o.paths, 1, 1LL << 40);
  o.dt_sim = r.positive("dt_sim", std::min(o.dt_sim, cfg.grid.dt));
  if (o.dt_sim > cfg.grid.dt * (1 + 1e-9))
    throw_input(r.path_of("dt_sim"), "dt_sim = " + show(o.dt_sim) + " exceeds the data grid's dt = " +
                                         show(cfg.grid.dt));
  double ratio = cfg.grid.dt / o.dt_sim;
  if (std::abs(ratio - std::round(ratio)) > 1e-6)
    throw_input(r.path_of("dt_sim"), "dt_sim = " + show(o.dt_sim) + " must divide the data grid's dt = " +
                                         show(cfg.grid.dt));
  o.bridge = r.boolean("bridge", o.bridge);
  o.block = r.integer_in("block", o.block, 1, 1 << 20);
  o.lift = r.choice("lift", o.lift, {"min_norm", "state"});
  if (o.lift == "state") o.lift_state = r.vector("lift_state", cfg.system.dim);
}

void parse_reference(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.reference;
  o.method = r.choice("method", o.method, {"auto", "riccati", "fd"});
  o.fd_points = int(r.integer_in("fd_points", o.fd_points, 11, 100000));
  o.fd_dt = r.positive("fd_dt", o.fd_dt);
  o.far_field_sd = r.positive("far_field_sd", o.far_field_sd);
  o.fd_rannacher_steps = int(r.integer_in("fd_rannacher_steps", o.fd_rannacher_steps, 0, 100));
  o.fd_split = r.boolean("fd_split", o.fd_split);
  o.riccati_tol = r.positive("riccati_tol", o.riccati_tol);
}

void parse_train(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.train;
  auto hidden = r.integers("hidden", std::vector<long long>(o.hidden.begin(), o.hidden.end()));
  for (size_t i = 0; i < hidden.size(); ++i)
    if (hidden[i] < 1)
      throw_input(r.path_of("hidden") + "[" + std::to_string(i) + "]",
                  "layer width must be >= 1, got " + std::to_string(hidden[i]));
  o.hidden.assign(hidden.begin(), hidden.end());
  o.activation = r.choice("activation", o.activation, {"tanh", "sin", "softplus", "gelu"});
  o.adam_steps = r.integer_in("adam_steps", o.adam_steps, 0, 100'000'000);
  o.lr = r.positive("lr", o.lr);
}

}  // namespace pirl::io
