// pirl control CONFIG [--model MODEL.pt]: closed-loop evaluation of the
// controller u = −σᵀ∇ₓV̂ from a learned value function, against the exact LQ
// controller and zero control, on the full n-dimensional SDE with common
// random numbers; then the importance-sampling refinement of u* at chosen
// states against the naive path-integral estimate (pipeline/control.hpp).
//
// The value model is `--model`, else control.model: "train" runs the
// reduced-MC + PINN stages of `pirl run` on the config's grid (model.pt lands
// in the run directory; the controller then uses that exported file), or a
// path to a model.pt. The PINN must have been trained on a box that covers
// the states the closed loop visits.
#include <cstdio>
#include <iostream>

#include "app/commands.hpp"
#include "io/control_report.hpp"
#include "pipeline/control.hpp"

namespace pirl::app {

void add_control_options(cxxopts::Options& o) {
  o.add_options()("model", "value model (TorchScript model.pt) to use instead of control.model",
                  cxxopts::value<std::string>());
}

namespace {

void print_control(const io::ControlSummary& s, const io::ExperimentConfig& cfg, const nlohmann::json& m,
                   const std::string& dir, bool trained) {
  const auto& cl = s.closed_loop.summary;
  std::printf("%s: %zu state(s) x %lld rollouts, %lld steps of dt = %g (n = %d), closed loop %.2f s\n", s.name.c_str(),
              s.states.size(), (long long)s.rollouts, (long long)cl.steps, cfg.control.dt, s.n, cl.wall_s);
  for (const auto& set : s.closed_loop.sets) {
    auto st = control::cost_stats(set.cost);
    std::printf("  cost %-8s %10.5f +- %.5f\n", set.controller.c_str(), st.mean, st.se);
  }
  const auto& cost = m["cost"];
  if (cost.contains("optimal")) std::printf("  Riccati value %.5f\n", cost["riccati_value"].get<double>());
  if (cost.contains("pinn_gap_pct"))
    std::printf("  PINN gap to optimal: %.3f %% +- %.3f %%\n", cost["pinn_gap_pct"].get<double>(),
                cost["pinn_gap_pct_se"].get<double>());
  if (m["refine"].contains("states"))
    for (const auto& st : m["refine"]["states"])
      std::printf("  refine state %lld: variance ratio naive/IS %.3g (control variate %.3g), PINN |v - v*| %.3g\n",
                  (long long)st["state"].get<int64_t>(), st["variance_ratio"].get<double>(),
                  st["variance_ratio_cv"].get<double>(), st["pinn_v_err"].get<double>());
  std::cout << "wrote " << dir << "/{metrics.json,control_costs.csv,*.png" << (trained ? ",model.pt" : "") << "}\n";
}

}  // namespace

int run_control(const CommandArgs& a) {
  io::ExperimentConfig cfg = a.load();
  pipeline::check_control_config(cfg);
  const bool model_flag = a.parsed && a.parsed->count("model");
  pipeline::ControlRunOptions opt;
  opt.model_file = model_flag ? io::value_model_file((*a.parsed)["model"].as<std::string>()) : cfg.control.model_file;
  opt.model_key = model_flag ? "--model" : "control.model";
  opt.command = a.command;
  {
    io::ExperimentConfig est = cfg;  // a --model file replaces the training
    est.control.model_file = opt.model_file;
    a.check_resources(est);
  }
  opt.open_dir = [&] { return a.run_dir(cfg); };
  const io::ControlSummary s = pipeline::control(cfg, a.context(cfg), opt);
  if (!a.writes()) return 0;  // rank 0 of a distributed run reports
  print_control(s, cfg, io::to_json(s), a.run_dir_path(cfg).string(), s.model.source == io::ModelSource::train);
  return 0;
}

}  // namespace pirl::app
