#include "io/features_report.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <sstream>
#include <thread>

#include "core/format.hpp"
#include "core/machine.hpp"
#include "core/progress.hpp"
#include "io/control_report.hpp"
#include "io/plot.hpp"
#include "io/reduced_model_json.hpp"
#include "io/run_report.hpp"

namespace pirl::io {

namespace {

using json = nlohmann::json;

json restart_json(const FeaturesRestartRow& r) {
  json j = {{"seed", r.seed}, {"assumption1_spread", std::isfinite(r.spread) ? json(r.spread) : json()},
            {"reconstruction_err_pct", r.rec}, {"representation_err_pct", r.rep_pct}, {"train_s", r.train_s}};
  if (!r.reduce_error.empty()) j["reduce_error"] = r.reduce_error;
  if (r.rec_after_refit) j["reconstruction_after_refit_pct"] = *r.rec_after_refit;
  return j;
}

// The measures of the kept restart's features on the held-out states.
void measures_json(const FeaturesSummary& s, json& metrics) {
  const auto& o = s.options;
  const auto& b = s.best;
  const auto& rep = b.rep;
  metrics["representation_err_pct"] = rep.pct;
  metrics["representation_err_pct_per_feature"] = rep.per_feature_pct;
  metrics["feature_mse"] = rep.mse;
  metrics["per_feature"] = json::array();  // the same, one object per analytic feature (for reports)
  for (size_t i = 0; i < rep.mse.size(); ++i)
    metrics["per_feature"].push_back(
        {{"feature", int(i) + 1}, {"mse", rep.mse[i]}, {"representation_err_pct", rep.per_feature_pct[i]}});
  metrics["reconstruction_err_pct"] = b.rec;
  if (o.refit_steps > 0)
    metrics["refit"] = {{"steps", b.refit.steps},
                        {"lbfgs_restarts", b.refit.lbfgs_restarts},
                        {"starts", o.refit_starts},
                        {"start_rc", b.refit.start_rc},
                        {"start_kept", b.refit.start_kept},
                        {"rc_before", b.refit.rc_before},
                        {"rc_after", b.refit.rc_after},
                        {"train_s", b.refit.train_s}};
  metrics["assumption1_spread"] = b.spread;
  metrics["assumption1"] = {{"spread_a", json::array()}, {"spread_drift", json::array()},
                            {"cross_diffusion", b.red.model.cross_diffusion}, {"tolerance", s.tolerance},
                            {"exact", b.red.model.exact}};
  for (const auto& f : b.red.features) {
    metrics["assumption1"]["spread_a"].push_back(f.spread_a);
    metrics["assumption1"]["spread_drift"].push_back(f.spread_drift);
  }
}

// The training of the kept restart: steps, rate, polish, final losses.
void training_json(const FeaturesSummary& s, json& metrics) {
  const auto& o = s.options;
  const auto& res = s.best.res;
  metrics["steps"] = res.steps;
  metrics["jet_isa"] = s.jet_isa;
  // This invocation's rate: its own Adam steps and seconds.
  metrics["steps_per_s"] =
      res.adam_s > 0 ? double(res.steps - std::max<int64_t>(0, res.resumed_from)) / res.adam_s : 0.0;
  // A checkpoint written before the Adam seconds were recorded: train_s lacks the earlier invocations'.
  if (res.adam_s_before < 0) metrics["train_s_lacks_earlier_adam"] = true;
  if (res.polish_steps > 0) {
    metrics["polish"] = {{"iterations", res.polish_steps},
                         {"lbfgs_restarts", res.polish_restarts},
                         {"states", res.polish_states},
                         {"sampling", enum_name(o.polish_sampling)},
                         {"w_rc", features::polish_w_rc(o)},
                         {"project", o.polish_project},
                         {"loss_before", res.polish_before}, {"loss_after", res.history.back()[1]},
                         {"ct_after", res.history.back()[3]}, {"train_s", res.polish_s}};
    if (o.polish_decoder_every > 0) {
      metrics["polish"]["decoder_every"] = o.polish_decoder_every;
      metrics["polish"]["decoder_fits"] = json::array();
      for (const auto& f : res.polish_decoder_rc)
        metrics["polish"]["decoder_fits"].push_back({{"step", int64_t(f[0])}, {"rc_before", f[1]}, {"rc_after", f[2]}});
    }
  }
  if (res.resumed_from >= 0) metrics["resumed_from"] = res.resumed_from;
  if (!res.history.empty())
    metrics["final_loss"] = {{"total", res.history.back()[1]}, {"rc", res.history.back()[2]}, {"ct", res.history.back()[3]}};
}

// The closed loop of one pipeline: each controller's mean cost, the PINN's
// and zero control's gaps to the exact LQ controller, and where it ran.
json control_json(const ControlSummary& c, const std::string& name) {
  const json m = to_json(c);
  json out = {{"dir", "pipeline_" + name + "/control"}, {"costs", m["costs"]}, {"cost", m["cost"]},
              {"notes", m["notes"]}};
  for (const char* key : {"pinn_gap_pct", "pinn_gap_pct_se", "zero_gap_pct", "zero_gap_pct_se"})
    if (m["cost"].contains(key)) out[key] = m["cost"][key];
  return out;
}

json loop_json(const FeaturesLoopSummary& l) {
  json cmp = json::object();
  cmp["decoder_on_grid_box"] = {{"min", l.decoder_min},           {"max", l.decoder_max},
                                {"train_cost_min", l.train_cost_min}, {"train_cost_max", l.train_cost_max},
                                {"leaves_cost_range", l.leaves_cost_range}};
  for (const auto& r : l.runs) {
    const json m = to_json(r.run);
    const json& st = m["state_eval"]["test"];
    cmp[r.name] = {{"config", r.config},
                   {"dir", "pipeline_" + r.name},
                   {"exact", m["exact"]},
                   {"state_eval", m["state_eval"]},
                   {"states_pct_err", st["pct_err"]},
                   {"states_v_abs_err", st["v_abs_err"]},
                   {"test", m["test"]},
                   {"mc_test", m["mc"].contains("test") ? m["mc"]["test"] : json()},
                   {"train_s", m["train_s"]},
                   {"wall_s", m["wall_s"]}};
    if (r.control) cmp[r.name]["control"] = control_json(*r.control, r.name);
  }
  cmp["states_pct_err_ratio"] = cmp["learned"]["states_pct_err"].get<double>() /
                                std::max(1e-300, cmp["analytic"]["states_pct_err"].get<double>());
  cmp["wall_s"] = l.wall_s;
  return cmp;
}

}  // namespace

json to_json(const FeaturesSummary& s) {
  json metrics;
  measures_json(s, metrics);
  metrics["train_s"] = s.train_s;  // every restart's training
  metrics["restarts"] = json::array();
  for (const auto& r : s.restarts) metrics["restarts"].push_back(restart_json(r));
  metrics["restart_kept"] = s.kept + 1;  // 1-based, as in restart_<i>/
  training_json(s, metrics);
  metrics["states"] = {{"train", s.n_train}, {"held_out", s.n_test}, {"n", s.n}};
  metrics["loss"] = enum_name(s.options.loss);
  metrics["eval_s"] = s.eval_s;
  metrics["wall_s"] = s.wall_s;
  if (s.loop) metrics["pipeline"] = loop_json(*s.loop);
  return metrics;
}

std::string loss_history_csv(const std::vector<std::array<double, 4>>& history) {
  std::ostringstream s;
  s << "step,loss,rc,ct\n" << std::setprecision(10);
  for (const auto& h : history) s << int64_t(h[0]) << "," << h[1] << "," << h[2] << "," << h[3] << "\n";
  return s.str();
}

namespace {

// Held-out states shown in features.csv and the plots.
int64_t shown(const FeaturesSummary& s) { return std::min<int64_t>(s.n_test, 2000); }

std::string features_csv(const FeaturesSummary& s) {
  const auto& L = s.best.L;
  const int64_t k = s.options.k;
  std::ostringstream o;
  o << std::setprecision(10);
  for (int j = 0; j < s.n; ++j) o << "x_" << j + 1 << ",";
  for (int i = 0; i < s.xi_test.cols(); ++i) o << "xi_" << i + 1 << ",";
  for (int i = 0; i < k; ++i) o << "xi_hat_" << i + 1 << ",";
  o << "c,r_hat\n";
  for (int64_t r = 0; r < shown(s); ++r) {
    for (int j = 0; j < s.n; ++j) o << s.test(r, j) << ",";
    for (int i = 0; i < s.xi_test.cols(); ++i) o << s.xi_test(r, i) << ",";
    for (int i = 0; i < k; ++i) o << L(r, i) << ",";
    o << s.c_test[r] << "," << s.best.rhat[r] << "\n";
  }
  return o.str();
}

// Each analytic feature against its best affine reconstruction from ξ̂; r̂
// against c; the losses.
void plot_features(const RunDir& dir, const FeaturesSummary& s) {
  const int64_t k = s.options.k;
  Eigen::MatrixXd D(s.n_test, k + 1);
  D.leftCols(k) = s.best.L;
  D.col(k).setOnes();
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(D);
  PlotSpec p;
  p.title = s.name + ": analytic features vs the best affine map of the learned ones (held-out states)";
  p.xlabel = "analytic xi_i";
  p.ylabel = "affine map of learned xi_hat";
  for (int i = 0; i < s.xi_test.cols(); ++i) {
    Eigen::VectorXd fit = D * qr.solve(Eigen::VectorXd(s.xi_test.col(i)));
    Series e;
    e.title = "xi_" + std::to_string(i + 1) + " (" + format_number(s.best.rep.per_feature_pct[size_t(i)], 3) + "%)";
    e.style = "points pt 7 ps 0.4";
    for (int64_t r = 0; r < shown(s); ++r) {
      e.x.push_back(s.xi_test(r, i));
      e.y.push_back(fit[r]);
    }
    p.series.push_back(e);
  }
  render_png(p, dir.file("features_scatter.png"));
  PlotSpec q;
  q.title = s.name + ": reconstructed cost r_hat(xi_hat) vs c(x) (" + format_number(s.best.rec, 3) + "%)";
  q.xlabel = "c(x)";
  q.ylabel = "r_hat(p_theta(x))";
  Series c;
  c.title = "held-out states";
  c.style = "points pt 7 ps 0.4";
  for (int64_t r = 0; r < shown(s); ++r) {
    c.x.push_back(s.c_test[r]);
    c.y.push_back(s.best.rhat[r]);
  }
  q.series.push_back(c);
  render_png(q, dir.file("reconstruction.png"));
  PlotSpec h;
  h.title = s.name + ": autoencoder losses";
  h.xlabel = "step";
  h.ylabel = "loss";
  h.logy = true;
  const char* names[] = {"total", "L_RC", "L_CT"};
  for (int col = 0; col < 3; ++col) {
    Series t;
    t.title = names[col];
    for (const auto& e : s.best.res.history)
      if (e[size_t(col + 1)] > 0) {
        t.x.push_back(e[0]);
        t.y.push_back(e[size_t(col + 1)]);
      }
    if (!t.x.empty()) h.series.push_back(t);
  }
  render_png(h, dir.file("loss.png"));
}

std::string restart_table(const FeaturesSummary& s) {
  const auto& o = s.options;
  std::ostringstream t;
  if (o.restarts <= 1) return t.str();
  t << "Restarts (kept: the smallest Assumption-1 spread; the representation error needs the analytic "
       "features and is not used to choose"
    << (o.refit_steps > 0 ? "; the decoder refit is the kept restart's only, and the reconstruction "
                            "errors here are from before it"
                          : "")
    << "):\n\n"
    << "| restart | seed | Assumption-1 spread | reconstruction error % | representation error % | "
       "train s |\n|---|---|---|---|---|---|\n";
  for (size_t i = 0; i < s.restarts.size(); ++i) {
    const auto& x = s.restarts[i];
    t << "| " << i + 1 << (int64_t(i) == s.kept ? " (kept)" : "") << " | " << x.seed << " | "
      << (std::isfinite(x.spread) ? format_number(x.spread, 3) : std::string("reduce check failed")) << " | " << format_number(x.rec, 3)
      << " | " << format_number(x.rep_pct, 3) << " | " << format_number(x.train_s, 3) << " |\n";
  }
  t << "\n";
  return t.str();
}

std::string polish_lines(const FeaturesSummary& s) {
  const auto& o = s.options;
  const auto& res = s.best.res;
  std::ostringstream p;
  if (res.polish_steps > 0)
    p << "- Polish: " << res.polish_steps << " L-BFGS iterations on " << res.polish_states
      << (o.polish_sampling == features::PolishSampling::sobol ? " scrambled Sobol" : "") << " states (tangential L_CT, w_RC "
      << format_number(features::polish_w_rc(o), 3) << (o.polish_project ? ", the decoder's output layer projected" : "")
      << "): loss " << format_number(res.polish_before, 3) << " -> " << format_number(res.history.back()[1], 3) << " in "
      << format_number(res.polish_s, 3) << " s\n";
  if (!res.polish_decoder_rc.empty())
    p << "- Decoder fits in the polish: " << res.polish_decoder_rc.size() << " (every " << o.polish_decoder_every
      << " iterations, " << o.polish_decoder_steps << " L-BFGS iterations each); L_RC "
      << format_number(res.polish_decoder_rc.front()[1], 3) << " -> " << format_number(res.polish_decoder_rc.front()[2], 3)
      << " at the first, " << format_number(res.polish_decoder_rc.back()[1], 3) << " -> "
      << format_number(res.polish_decoder_rc.back()[2], 3) << " at the last\n";
  if (o.refit_steps > 0)
    p << "- Decoder refit: " << s.best.refit.steps << " " << enum_name(o.refit_optimizer) << " steps: L_RC "
      << format_number(s.best.refit.rc_before, 3) << " -> " << format_number(s.best.refit.rc_after, 3) << " in "
      << format_number(s.best.refit.train_s, 3) << " s\n";
  return p.str();
}

std::string loop_report(const FeaturesLoopSummary& l) {
  std::ostringstream r;
  if (l.leaves_cost_range) r << "**Warning:** " << l.warning << "\n";
  r << "## The pipeline on learned features\n\n"
    << "`pirl run` on the learned features (encoder.pt, with its decoder as the cost) and on the analytic "
       "ones, both evaluated at the same states of the box against the analytic reduction's exact "
       "solution (`evaluate.states`).\n\n"
    << "| pipeline | Assumption 1 | % error of phi at states, t = " << format_number(l.test_t)
    << " | abs error of V at states | PINN % error on its own grid | MC data % error | train s | run |\n"
    << "|---|---|---|---|---|---|---|---|\n";
  for (const auto& run : l.runs) {
    const json m = to_json(run.run);
    const json& st = m["state_eval"]["test"];
    const std::string& name = run.name;
    r << "| " << name << " | " << (m["exact"].get<bool>() ? "holds" : "fails") << " | "
      << format_number(st["pct_err"].get<double>(), 3) << " | " << format_number(st["v_abs_err"].get<double>(), 3) << " | "
      << format_number(m["test"]["pct_err"].get<double>(), 3) << " | "
      << (m["mc"].contains("test") ? format_number(m["mc"]["test"]["pct_err"].get<double>(), 3) : std::string("-")) << " | "
      << format_number(m["train_s"].get<double>(), 3) << " | [pipeline_" << name << "](pipeline_" << name << "/report.md) |\n";
  }
  r << "\nThe learned pipeline's own grid error is against the finite-difference solution of its fitted "
       "reduced model; the state errors of both are against the same ground truth.\n\n";
  if (l.runs.empty() || !l.runs.front().control) return r.str();
  r << "### Control on the learned features\n\n"
    << "`pirl control` with each pipeline's value model: u = -sigma^T grad_x V(p(x), t), the gradient through the "
       "encoder by autograd for the learned features. Both closed loops pay the analytic cost (the learned "
       "pipeline's `evaluate.truth`), from the same initial states with the same noise, against the same exact LQ "
       "controller.\n\n"
    << "| pipeline | PINN cost | exact LQ cost | zero-control cost | PINN gap to LQ, % | run |\n|---|---|---|---|---|---|\n";
  for (const auto& run : l.runs) {
    if (!run.control) continue;
    const json c = control_json(*run.control, run.name);
    auto mean = [&](const char* who) {
      return c["cost"].contains(who) ? format_number(c["cost"][who]["mean"].get<double>(), 6) : std::string("-");
    };
    r << "| " << run.name << " | " << mean("pinn") << " | " << mean("optimal") << " | " << mean("zero") << " | "
      << (c.contains("pinn_gap_pct") ? format_number(c["pinn_gap_pct"].get<double>(), 3) + " ± " +
                                           format_number(c["pinn_gap_pct_se"].get<double>(), 2)
                                     : std::string("-"))
      << " | [pipeline_" << run.name << "/control](pipeline_" << run.name << "/control/metrics.json) |\n";
  }
  r << "\n";
  return r.str();
}

std::string features_report_md(const FeaturesSummary& s) {
  const auto& o = s.options;
  const auto& b = s.best;
  const auto& res = b.res;
  std::ostringstream r;
  r << "# " << s.name << ": learned features\n\n"
    << "Machine: " << cpu_model_name() << ", " << std::thread::hardware_concurrency() << " cores. Date: " << today_utc()
    << ".\n\n"
    << "- System: " << s.system << "; analytic features: " << s.analytic_features << "\n"
    << "- Autoencoder: encoder " << json(o.encoder).dump() << " -> k = " << o.k << ", decoder "
    << json(o.decoder).dump() << ", " << enum_name(o.activation) << "; loss w_RC = " << o.w_rc << ", w_CT = " << o.w_ct << " ("
    << enum_name(o.loss) << ")\n"
    << "- States: " << s.n_train << " training, " << s.n_test << " held-out; " << res.steps << " Adam steps of batch "
    << o.batch << " in " << format_number(res.train_s - res.polish_s, 3) << " s\n"
    << polish_lines(s) << "\n"
    << "| measure | value |\n|---|---|\n"
    << "| representation error (best affine map of learned to analytic features) | " << format_number(b.rep.pct) << "% |\n"
    << "| reconstruction error of c(x) | " << format_number(b.rec) << "% |\n"
    << "| Assumption-1 spread on the learned features (reduce machinery) | " << format_number(b.spread, 3) << " |\n"
    << "| cross-diffusion of the learned features | " << format_number(b.red.model.cross_diffusion, 3) << " |\n\n"
    << restart_table(s) << (s.loop ? loop_report(*s.loop) : std::string())
    << "![features](features_scatter.png)\n\n![reconstruction](reconstruction.png)\n\n![loss](loss.png)\n\n"
    << "`encoder.pt` is the feature map: `torch.jit.load(\"encoder.pt\")(x)` gives xi_hat, `.decode(xi)` the "
       "cost; a config uses it as `\"features\": {\"type\": \"torchscript\", \"path\": \"encoder.pt\", \"k\": "
    << o.k << "}`.\n";
  return r.str();
}

}  // namespace

void write_features_records(const RunDir& dir, const FeaturesSummary& s) {
  json reduced = to_json(s.best.red.model);
  reduced["cost"] = "the decoder of encoder.pt (its decode method), r(xi) learned from c(x)";
  dir.write_json("reduced_model.json", reduced);
  dir.write_text("loss_history.csv", loss_history_csv(s.best.res.history));
  dir.write_text("features.csv", features_csv(s));
  plot_features(dir, s);
  dir.write_text("report.md", features_report_md(s));
}

json write_features_sweep(const RunDir& dir, const Experiment& ex, const std::vector<FeaturesSweepPoint>& points,
                          uint64_t seed, double invocation_wall_s) {
  // The measures compared across points: each point's metrics.json value, one
  // column of sweep.csv and of report.md each.
  static const char* const kMeasures[] = {"representation_err_pct", "reconstruction_err_pct", "assumption1_spread",
                                          "train_s"};
  std::string csv = "point";
  for (const auto& ax : ex.axes) csv += "," + ax.key;
  for (const char* key : kMeasures) csv += std::string(",") + key;
  csv += "\n";
  json rows = json::array();
  int kept = 0;
  double points_wall = 0;
  for (const auto& p : points) {
    const json& m = p.metrics;
    kept += p.kept ? 1 : 0;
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
      csv += "," + format_number(m[key].get<double>(), 8);
    }
    csv += "\n";
    rows.push_back(point);
  }
  dir.write_text("sweep.csv", csv);
  json axes = json::array();
  for (const auto& ax : ex.axes) axes.push_back({{"key", ax.key}, {"values", ax.values}});
  // wall_s: the points' own wall times summed (what one invocation running
  // them in turn takes), kept points included.
  json metrics = {{"name", ex.base.name}, {"scale", ex.scale},     {"sweep", axes},
                  {"points", rows},       {"wall_s", points_wall}, {"invocation_wall_s", invocation_wall_s},
                  {"kept_points", kept}};
  std::ostringstream r;
  r << "# " << ex.base.name << ": feature-learning sweep\n\n"
    << "Generated by `pirl features " << ex.base.source << "` on " << today_utc() << ", " << cpu_model_name()
    << ", seed " << seed << " for every point, scale `" << ex.scale << "`. Wall time "
    << format_duration(points_wall) << " (the points' own, summed)";
  if (kept > 0)
    r << "; " << kept << " of the " << rows.size() << " points were run by earlier invocations and kept (--resume)";
  r << ".\n\n"
    << "| point | representation error % | reconstruction error % | Assumption-1 spread | train s | run |\n"
    << "|---|---|---|---|---|---|\n";
  for (const auto& p : rows) {
    r << "| " << p["label"].get<std::string>() << " | ";
    for (const char* key : kMeasures) r << format_number(p[key].get<double>(), 3) << " | ";
    r << "[" << p["dir"].get<std::string>() << "](" << p["dir"].get<std::string>() << "/report.md) |\n";
  }
  bool any_with = false;
  for (const auto& p : rows) any_with |= p.contains("with");
  if (any_with) {
    r << "\nSettings bound to a swept value (the `with` of its entry in the sweep):\n\n";
    for (const auto& p : rows)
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
  return metrics;
}

}  // namespace pirl::io
