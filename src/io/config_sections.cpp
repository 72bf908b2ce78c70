// Parsers for the simulate, reference and train sections.
#include "core/error.hpp"
#include "io/config.hpp"

namespace pirl::io {

void parse_simulate(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.simulate;
  o.mode = r.choice("mode", sampling::SimulateMode::reduced);
  // Two paths at least: every estimate carries a standard error.
  o.paths = r.integer_in("paths", o.paths, 2, 1LL << 40);
  o.dt_sim = r.positive("dt_sim", std::min(o.dt_sim, cfg.grid.dt));
  if (o.dt_sim > cfg.grid.dt * (1 + 1e-9))
    throw_input(r.path_of("dt_sim"), "dt_sim = " + show(o.dt_sim) + " exceeds the data grid's dt = " +
                                         show(cfg.grid.dt));
  double ratio = cfg.grid.dt / o.dt_sim;
  if (std::abs(ratio - std::round(ratio)) > 1e-6)
    throw_input(r.path_of("dt_sim"), "dt_sim = " + show(o.dt_sim) + " must divide the data grid's dt = " +
                                         show(cfg.grid.dt));
  // Every horizon (T - t or t) must be a whole number of Euler steps.
  const bool value = cfg.problem.kind == reduction::ProblemKind::value;
  for (double t : cfg.grid.t) {
    double h = value ? cfg.problem.T - t : t;
    double q = h / o.dt_sim;
    if (std::abs(q - std::round(q)) > 1e-6 * std::max(1.0, q))
      throw_input(r.path_of("dt_sim"), "dt_sim = " + show(o.dt_sim) + " does not divide the horizon " +
                                           show(h) + " of grid time t = " + show(t));
  }
  o.bridge = r.boolean("bridge", o.bridge);
  o.block = r.integer_in("block", o.block, 1, 1 << 20);
  o.lift = r.choice("lift", o.lift);
  if (o.lift == sampling::Lift::state) o.lift_state = r.vector("lift_state", cfg.system.dim);
  o.quadrature = r.choice("quadrature", o.quadrature);
  o.output = r.choice("output", o.output);
  if (!value && o.output == sampling::ValueColumn::V)
    throw_input(r.path_of("output"), "\"V\" applies to value problems only, got a safety problem");
  o.states.clear();
  if (r.has("states")) {
    if (o.mode != sampling::SimulateOptions::Mode::full)
      throw_input(r.path_of("states"), std::string("explicit start states need mode \"full\", got \"") + enum_name(o.mode) + "\"");
    Eigen::MatrixXd S = r.matrix("states", std::nullopt, cfg.system.dim);
    for (int i = 0; i < S.rows(); ++i) o.states.push_back(S.row(i).transpose());
  }
  if (!value && o.bridge && o.mode == sampling::SimulateOptions::Mode::full &&
      cfg.features.kind == systems::FeatureSpec::Kind::squared_norm)
    throw_input(r.path_of("bridge"), "the Brownian-bridge correction of a full-dimensional run needs linear "
                                     "features; set it to false or use mode \"reduced\"");
  {
    static const json empty = json::object();
    json sub_resolved;
    ObjectReader sc = r.has("sample_complexity") ? r.object("sample_complexity")
                                                 : ObjectReader(empty, r.path_of("sample_complexity"), &sub_resolved);
    auto& c = o.sample_complexity;
    auto paths = sc.integers("paths", std::vector<long long>(c.paths.begin(), c.paths.end()));
    if (paths.empty()) throw_input(sc.path_of("paths"), "expected at least one path count");
    for (size_t i = 0; i < paths.size(); ++i)
      if (paths[i] < 2)
        throw_input(sc.path_of("paths") + "[" + std::to_string(i) + "]",
                    "expected at least 2 paths, got " + std::to_string(paths[i]));
    c.paths.assign(paths.begin(), paths.end());
    std::vector<sampling::SimulateMode> modes;
    if (sc.has("modes")) {
      const json& m = sc.raw("modes");
      if (!m.is_array() || m.empty())
        throw_input(sc.path_of("modes"), "expected a non-empty array of \"full\" / \"reduced\", got " + show(m));
      for (size_t i = 0; i < m.size(); ++i) {
        const auto mode = m[i].is_string() ? parse_enum<sampling::SimulateMode>(m[i].get<std::string>()) : std::nullopt;
        if (!mode)
          throw_input(sc.path_of("modes") + "[" + std::to_string(i) + "]",
                      "expected \"full\" or \"reduced\", got " + show(m[i]));
        modes.push_back(*mode);
      }
    } else {
      modes = c.modes;
    }
    sc.record("modes", json(enum_name_list(modes)));
    c.modes = modes;
    // evaluate.test_t is parsed after this section: a negative t means
    // "the first test slice", resolved by the command.
    c.t = sc.number("t", -1.0);
    if (c.t >= 0) {
      bool on_grid = false;
      for (double t : cfg.grid.t) on_grid |= std::abs(t - c.t) <= 1e-9 * std::max(1.0, std::abs(t));
      if (!on_grid) throw_input(sc.path_of("t"), "slice t = " + show(c.t) + " is not a time of the data grid");
    }
    sc.finish();
    if (!r.has("sample_complexity")) r.record("sample_complexity", sub_resolved);
  }
}

void parse_reference(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.reference;
  o.method = r.choice("method", o.method);
  o.fd_points = int(r.integer_in("fd_points", o.fd_points, 11, 100000));
  o.fd_dt = r.positive("fd_dt", o.fd_dt);
  o.far_field_sd = r.positive("far_field_sd", o.far_field_sd);
  o.fd_rannacher_steps = int(r.integer_in("fd_rannacher_steps", o.fd_rannacher_steps, 0, 100));
  o.fd_split = r.boolean("fd_split", o.fd_split);
  o.riccati_tol = r.positive("riccati_tol", o.riccati_tol);
}

void parse_train(ObjectReader& r, ExperimentConfig& cfg) {
  auto& o = cfg.train;
  const bool value = cfg.problem.kind == reduction::ProblemKind::value;
  const double T = cfg.problem.T;
  auto hidden = r.integers("hidden", std::vector<long long>(o.hidden.begin(), o.hidden.end()));
  if (hidden.empty()) throw_input(r.path_of("hidden"), "expected at least one hidden layer, got []");
  for (size_t i = 0; i < hidden.size(); ++i)
    if (hidden[i] < 1 || hidden[i] > 65536)
      throw_input(r.path_of("hidden") + "[" + std::to_string(i) + "]",
                  "layer width must be in 1..65536, got " + std::to_string(hidden[i]));
  o.hidden.assign(hidden.begin(), hidden.end());
  o.activation = r.choice("activation", o.activation);
  o.init = r.choice("init", o.init);
  o.normalize = r.boolean("normalize", o.normalize);
  o.output = r.choice_or_auto("output", o.output);
  using models::OutputTransform;
  if ((o.output == OutputTransform::value_exp && !value) || (o.output == OutputTransform::safety_linear && value))
    throw_input(r.path_of("output"), std::string("\"") + enum_name(*o.output) + "\" does not fit a " +
                                         reduction::to_string(cfg.problem.kind) + " problem");
  o.dtype = r.choice("dtype", o.dtype);
  using models::Derivatives;
  o.derivatives = r.choice("derivatives", o.derivatives, {Derivatives::autograd, Derivatives::jet, Derivatives::automatic});

  o.protocol = r.choice("protocol", o.protocol);
  // A [lo, hi] time interval inside [0, T].
  auto interval = [&](const char* key, std::vector<double> def) {
    auto v = r.numbers(key, def);
    if (v.empty()) return v;
    if (v.size() != 2) throw_input(r.path_of(key), "expected [lo, hi], got " + show(json(v)));
    if (!(v[0] <= v[1])) throw_input(r.path_of(key), "lo " + show(v[0]) + " exceeds hi " + show(v[1]));
    if (v[0] < -1e-12 || v[1] > T + 1e-9)
      throw_input(r.path_of(key), "interval " + show(json(v)) + " is outside the domain [0, problem.T = " +
                                      show(T) + "]");
    return v;
  };
  if (o.interior_t.empty()) o.interior_t = value ? std::vector<double>{T * 2.0 / 3.0, T} : std::vector<double>{0.0, T / 2.0};
  o.interior_t = interval("interior_t", o.interior_t);
  o.exclude_test = r.boolean("exclude_test", o.exclude_test);
  o.strict_data = r.boolean("strict_data", o.strict_data);

  o.w_pde = r.nonnegative("w_pde", o.w_pde);
  o.w_data = r.nonnegative("w_data", o.w_data);
  o.residual = r.choice_or_auto("residual", o.residual);
  if (o.residual == pde::ResidualScale::log && !value)
    throw_input(r.path_of("residual"), "\"log\" scales the value PDE; safety residuals are plain");
  o.data_loss = r.choice_or_auto("data_loss", o.data_loss);

  o.collocation = r.integer_in("collocation", o.collocation, 0, 10'000'000);
  o.sampler = r.choice("sampler", o.sampler);
  o.resample_every = r.integer_in("resample_every", o.resample_every, 0, 100'000'000);
  o.anchors = r.boolean("anchors", o.anchors);
  if (o.pde_t.empty() && !cfg.grid.t.empty()) o.pde_t = {cfg.grid.t.front(), cfg.grid.t.back()};
  o.pde_t = interval("pde_t", o.pde_t);
  if (o.pde_t.size() == 2 && !(o.pde_t[1] > o.pde_t[0]))
    throw_input(r.path_of("pde_t"), "the PDE time domain must have positive length, got " + show(json(o.pde_t)));

  o.adam_steps = r.integer_in("adam_steps", o.adam_steps, 0, 100'000'000);
  o.lr = r.positive("lr", o.lr);
  o.lr_schedule = r.choice("lr_schedule", o.lr_schedule);
  o.lr_final = r.positive("lr_final", o.lr_final);
  o.lbfgs_steps = r.integer_in("lbfgs_steps", o.lbfgs_steps, 0, 100'000'000);
  o.lbfgs_history = r.integer_in("lbfgs_history", o.lbfgs_history, 1, 10'000);
  o.lbfgs_chunk = r.integer_in("lbfgs_chunk", o.lbfgs_chunk, 1, 100'000);
  o.log_every = r.integer_in("log_every", o.log_every, 1, 100'000'000);
  o.checkpoint_every = r.integer_in("checkpoint_every", o.checkpoint_every, 0, 100'000'000);
  if (o.adam_steps + o.lbfgs_steps == 0) throw_input(r.path_of("adam_steps"), "adam_steps + lbfgs_steps must be > 0");
}

void parse_evaluate(ObjectReader& e, ExperimentConfig& cfg) {
  auto& o = cfg.evaluate;
  o.test_t = e.numbers("test_t", {});
  for (size_t i = 0; i < o.test_t.size(); ++i) {
    double t = o.test_t[i];
    if (t < 0 || t > cfg.problem.T + 1e-12) {
      std::ostringstream s;
      s << "test slice t = " << t << " is outside the domain [0, " << cfg.problem.T << "]";
      throw_input("evaluate.test_t[" + std::to_string(i) + "]", s.str());
    }
  }
  if (e.has("states")) {
    auto s = e.object("states");
    o.states = s.integer_in("count", 2000, 1, 1 << 24);
    o.states_lower = box_bound(s, "lower", cfg.n(), 0.0);
    o.states_upper = box_bound(s, "upper", cfg.n(), 1.0);
    for (int j = 0; j < cfg.n(); ++j)
      if (!(o.states_upper[size_t(j)] > o.states_lower[size_t(j)]))
        throw_input(s.path_of("upper"), "coordinate " + std::to_string(j) + ": upper = " +
                                            show(o.states_upper[size_t(j)]) + " must exceed lower = " +
                                            show(o.states_lower[size_t(j)]));
    s.finish();
    if (o.test_t.empty())
      throw_input(e.path_of("states"), "the state evaluation reports the test slices: give evaluate.test_t");
  }
  if (e.has("full_check")) {
    auto s = e.object("full_check");
    o.full_check_states = s.integer_in("states", 200, 1, 1 << 20);
    o.full_check_paths = s.integer_in("paths", 1000, 2, int64_t(1) << 32);
    o.full_check_scale = s.positive("scale", 1.0);
    s.finish();
    if (o.test_t.empty())
      throw_input(e.path_of("full_check"), "the full-dimensional check reports the test slices: give evaluate.test_t");
  }
  if (e.has("truth")) {
    // It serves the state evaluation and the control command.
    const bool control = !cfg.control.initial_states.empty() || !cfg.control.initial_features.empty();
    if (!e.has("states") && !control)
      throw_input(e.path_of("truth"),
                  "the truth is used by the state evaluation and by control: give evaluate.states or a control section");
    auto tr = e.object("truth");
    ExperimentConfig tmp = cfg;  // the truth's sections, parsed by the same rules as the config's own
    parse_required_section(tr, "features", parse_features, tmp);
    parse_required_section(tr, "cost", parse_cost, tmp);
    tr.finish();
    o.has_truth = true;
    o.truth_features = tmp.features;
    o.truth_cost = tmp.cost;
  }
}

}  // namespace pirl::io
