#include "io/run_report.hpp"

#include <cmath>
#include <cstdio>
#include <iomanip>
#include <map>
#include <sstream>

#include "core/format.hpp"
#include "core/machine.hpp"
#include "core/progress.hpp"
#include "io/plot.hpp"
#include "io/reduced_model_json.hpp"
#include "io/training_json.hpp"

namespace pirl::io {

namespace {

using json = nlohmann::json;

const char* quantity(const RunSummary& s) { return s.safety ? "F" : "phi"; }

}  // namespace

json to_json(const McSliceError& e) {
  return {{"t", e.t}, {"abs_err", e.abs_err}, {"pct_err", e.pct_err}, {"mean_stderr", e.mean_se}};
}

json to_json(const RunSummary& s) {
  json m = train_metrics_json(s.train, s.evaluate.grid);
  const auto& red = s.reduce.reduction;
  m["reduce"] = to_json(red);
  m["reduce"]["features"] = to_json(red.model)["features"];
  m["exact"] = red.model.exact;
  m["reference"] = {{"method", enum_name(s.reference.solver.method)}, {"reason", s.reference.solver.reason},
                    {"points", s.reference.points}, {"wall_s", s.reference.wall_s}};
  const auto& ss = s.simulate.sampler;
  m["simulate"] = {{"sampler", ss.sampler},        {"estimator", ss.estimator},
                   {"paths", ss.paths},            {"paths_per_start", ss.paths_per_start},
                   {"dt_sim", ss.dt_sim},          {"wall_s", ss.wall_s},
                   {"paths_per_s", ss.paths_per_s}, {"normals_per_s", ss.normals_per_s}};
  json slices = json::array();
  for (const auto& e : s.evaluate.mc_slices) slices.push_back(to_json(e));
  m["mc"] = {{"slices", slices}};
  if (s.evaluate.mc_test)
    m["mc"]["test"] = {{"t", s.evaluate.mc_test->t},
                       {"abs_err", s.evaluate.mc_test->abs_err},
                       {"pct_err", s.evaluate.mc_test->pct_err}};
  if (s.evaluate.states) m["state_eval"] = to_json(*s.evaluate.states);
  if (s.evaluate.full_check) m["full_check"] = to_json(*s.evaluate.full_check);
  m["plots"] = s.plots;
  m["stages"] = {{"reduce_s", s.reduce.wall_s},          {"reference_s", s.reference.wall_s},
                 {"simulate_s", s.simulate.wall_s},      {"train_s", s.train_stage_s},
                 {"evaluate_s", s.evaluate_stage_s},     {"total_s", s.total_s}};
  m["wall_s"] = s.total_s;
  return m;
}

namespace {

// One series point: (ξ_1, value) for k = 1, (ξ_1, ξ_2, value) for k = 2.
void add_point(Series& s, const Eigen::VectorXd& xi, double v, int k) {
  s.x.push_back(xi[0]);
  if (k == 2) {
    s.y.push_back(xi[1]);
    s.z.push_back(v);
  } else {
    s.y.push_back(v);
  }
}

}  // namespace

void plot_run(const RunDir& dir, const ExperimentConfig& cfg, const std::vector<training::HistoryRow>& history,
              RunSummary& s) {
  auto plot = [&](const PlotSpec& spec, const std::string& name) {
    std::string why;
    if (render_png(spec, dir.file(name), &why))
      s.plots.push_back(name);
    else
      s.plot_notes.push_back(name + ": " + why);
  };
  const int k = s.k;
  const char* q = quantity(s);
  for (const auto& sl : s.evaluate.surfaces) {
    if (k > 2) continue;
    PlotSpec sp;
    sp.title = cfg.name + ": " + q + " at t = " + format_number(sl.t) + " (horizon " + format_number(s.safety ? sl.t : cfg.problem.T - sl.t) +
               ")";
    Series ex{std::string("exact (") + enum_name(s.reference.solver.method) + ")", {}, {}, {}, k == 2 ? "points pt 6 ps 1.2" : "lines lw 2"};
    Series pn{"PINN", {}, {}, {}, k == 2 ? "points pt 7 ps 0.7" : "lines dt 2 lw 2"};
    Series mc{"Monte Carlo", {}, {}, {}, "points pt 2 ps 0.8"};
    for (size_t i = 0; i < sl.xi.size(); ++i) {
      add_point(ex, sl.xi[i], sl.exact[i], k);
      add_point(pn, sl.xi[i], sl.pinn[i], k);
    }
    for (size_t i = 0; i < sl.mc_xi.size(); ++i) add_point(mc, sl.mc_xi[i], sl.mc[i], k);
    sp.three_d = k == 2;
    sp.xlabel = "xi_1";
    sp.ylabel = k == 2 ? "xi_2" : q;
    sp.zlabel = q;
    sp.series = {ex, pn, mc};
    plot(sp, "surface_t" + format_number(sl.t) + ".png");
  }
  {
    PlotSpec sp;
    sp.title = cfg.name + ": training loss";
    sp.xlabel = "step";
    sp.ylabel = "loss";
    sp.logy = true;
    Series l{"total", {}, {}, {}, "lines lw 2"}, p{"PDE residual", {}, {}, {}, "lines"}, d{"data", {}, {}, {}, "lines"};
    for (const auto& h : history) {
      if (h.loss > 0) { l.x.push_back(double(h.step)); l.y.push_back(h.loss); }
      if (h.pde > 0) { p.x.push_back(double(h.step)); p.y.push_back(h.pde); }
      if (h.data > 0) { d.x.push_back(double(h.step)); d.y.push_back(h.data); }
    }
    sp.series = {l, p, d};
    plot(sp, "loss.png");
  }
  {
    PlotSpec sp;
    sp.title = cfg.name + ": mean absolute error of " + q + " vs t";
    sp.xlabel = "t";
    sp.ylabel = "mean |error|";
    sp.logy = true;
    Series pn{"PINN", {}, {}, {}, "linespoints pt 7"}, mc{"Monte Carlo", {}, {}, {}, "linespoints pt 2"};
    for (const auto& e : s.evaluate.grid.slices) {
      pn.x.push_back(e.t);
      pn.y.push_back(e.abs_err);
    }
    for (const auto& e : s.evaluate.mc_slices) {
      mc.x.push_back(e.t);
      mc.y.push_back(e.abs_err);
    }
    sp.series = {pn, mc};
    plot(sp, "error_vs_t.png");
  }
}

namespace {

void reduction_section(std::ostream& r, const ExperimentConfig& cfg, const RunSummary& s) {
  const auto& red = s.reduce.reduction;
  const auto& model = red.model;
  r << "## Reduction\n\n"
    << "n = " << s.n << " states, k = " << s.k << " features (" << s.reduce.features << "). Method: " << red.method
    << ". Assumption 1 "
    << (model.exact ? "**holds**: the reduction is exact." : "**fails**: the reduced model is an approximation.")
    << "\n\n| feature | alpha(xi) | drift alpha*beta(xi) | spread of a | spread of a*b |\n|---|---|---|---|---|\n";
  for (int i = 0; i < model.k(); ++i)
    r << "| xi_" << i + 1 << " | " << model.features[size_t(i)].alpha.describe() << " | "
      << model.features[size_t(i)].drift.describe() << " | " << format_number(red.features[size_t(i)].spread_a, 2) << " | "
      << format_number(red.features[size_t(i)].spread_drift, 2) << " |\n";
  for (const auto& n : red.notes) r << "\n- " << n;
}

void errors_section(std::ostream& r, const ExperimentConfig& cfg, const RunSummary& s) {
  const auto& ev = s.evaluate.grid;
  r << "## Errors against the exact reference\n\n"
    << "Paper's metrics (appendix): absolute error = mean |pred - truth|, percentage error = mean |pred - truth| / "
       "|truth| x 100, over the slice.\n\n"
    << "| slice | horizon | PINN abs | PINN % | MC abs | MC % |\n|---|---|---|---|---|---|\n";
  for (size_t i = 0; i < ev.slices.size(); ++i) {
    const auto& e = ev.slices[i];
    const auto& m = s.evaluate.mc_slices[i];
    bool test = false;
    for (double t : cfg.evaluate.test_t) test |= std::abs(t - e.t) < 1e-9;
    r << "| t = " << format_number(e.t) << (test ? " (test)" : "") << " | " << format_number(s.safety ? e.t : cfg.problem.T - e.t)
      << " | " << format_number(e.abs_err, 3) << " | " << format_number(e.pct_err, 3) << " | " << format_number(m.abs_err, 3) << " | "
      << format_number(m.pct_err, 3) << " |\n";
  }
  r << "\nTest slice(s): PINN abs " << format_number(ev.test.abs_err, 3) << ", pct " << format_number(ev.test.pct_err, 3) << "%";
  if (!s.safety) r << ", |V error| " << format_number(ev.test.v_abs_err, 3);
  r << "; on test points never used as data: pct " << format_number(ev.test_unseen.pct_err, 3) << "% ("
    << ev.test_unseen.points << " points).\n\n";
}

void full_check_section(std::ostream& r, const ExperimentConfig& cfg, const RunSummary& s) {
  const auto& fc = *s.evaluate.full_check;
  r << "## Independent full-dimensional check\n\n"
    << fc.states << " states x on level sets of p over the grid box; at each, " << fc.paths
    << " paths of the full n = " << s.n << " SDE (Euler-Maruyama, dt_sim = " << format_number(cfg.simulate.dt_sim)
    << ") against the PINN at (p(x), t), at the test slice(s). No part of the reduction enters the Monte Carlo.\n\n"
    << "| rows | PINN vs MC abs | PINN vs MC % | within 3 SE | median SE | max SE |\n|---|---|---|---|---|---|\n"
    << "| " << fc.rows.size() << " | " << format_number(fc.abs_err, 3) << " | " << format_number(fc.pct_err, 3) << " | "
    << format_number(100.0 * fc.within_3se, 3) << "% | " << format_number(s.safety ? fc.median_rel_se : 100.0 * fc.median_rel_se, 3)
    << (s.safety ? "" : "%") << " | " << format_number(s.safety ? fc.max_rel_se : 100.0 * fc.max_rel_se, 3) << (s.safety ? "" : "%")
    << " |\n\n"
    << (s.safety ? "SE: absolute standard error of F." : "SE: standard error relative to phi.") << " Per-state rows: full_check.csv.\n\n";
}

void states_section(std::ostream& r, const ExperimentConfig& cfg, const RunSummary& s) {
  const auto& se = *s.evaluate.states;
  r << "## Errors at states of the full system\n\n"
    << se.states << " states x uniform in the box evaluate.states; the PINN at (p(x), t) "
    << "against the exact " << se.truth_method << " solution at (xi(x), t) of "
    << (cfg.evaluate.has_truth ? "the truth's features (" + se.truth_features + ")"
                               : std::string("the config's own features"))
    << ". " << se.outside_field_box << " of the states map outside the PINN's feature grid.\n\n"
    << "| slice | horizon | % error | abs error |" << (s.safety ? "" : " abs error of V |") << "\n|---|---|---|---|"
    << (s.safety ? "" : "---|") << "\n";
  for (const auto& e : se.slices) {
    r << "| t = " << format_number(e.t) << " | " << format_number(s.safety ? e.t : cfg.problem.T - e.t) << " | " << format_number(e.pct_err, 3)
      << " | " << format_number(e.abs_err, 3) << " |";
    if (!s.safety) r << " " << format_number(e.v_abs_err, 3) << " |";
    r << "\n";
  }
  r << "\n";
}

}  // namespace

namespace {

// The dataset's diagnostics (training/data_checks.hpp): one line when it
// passes them, else a list of the findings.
void data_checks_lines(std::ostream& r, const training::DataCheckReport& c) {
  std::string checks;
  for (const auto& k : c.checks) checks += (checks.empty() ? "" : ", ") + k;
  if (c.ok()) {
    r << "Data checks (" << checks << "): no findings.\n\n";
    return;
  }
  r << "**Data checks (" << checks << "): " << c.findings.size() << " finding(s).**\n\n";
  for (const auto& f : c.findings) r << "- " << f.check << ": " << f.message << "\n";
  r << "\n";
}

}  // namespace

std::string run_report_md(const ExperimentConfig& cfg, const RunSummary& s) {
  std::ostringstream r;
  const auto& ss = s.simulate.sampler;
  const auto& tr = s.train;
  r << "# " << cfg.name << "\n\n"
    << "Generated by `pirl run " << cfg.source << "` on " << today_utc() << ", " << cpu_model_name() << ", seed "
    << s.seed << ", " << s.threads << " thread(s). Wall time " << format_duration(s.total_s) << ".\n\n";
  if (!s.reduce.reduction.model.exact)
    r << "> **Inexact reduction.** Assumption 1 fails for these features and the run went on with the fitted "
         "reduced model (reduction.allow_inexact). Every number below, the reference included, comes from that "
         "fit, not from the system itself"
      << (s.evaluate.full_check || s.evaluate.states
              ? "; only the errors at states of the full system below measure the system itself."
              : ".")
      << "\n\n";
  reduction_section(r, cfg, s);
  r << "\n## Reference\n\n" << enum_name(s.reference.solver.method) << ": " << s.reference.solver.reason << ".\n\n"
    << "## Data\n\n" << ss.sampler << " Monte Carlo (" << ss.estimator << "), " << ss.paths_per_start
    << " paths per start point, " << ss.starts << " start points, dt_sim = " << ss.dt_sim << ", " << format_number(ss.wall_s, 3)
    << " s.\n\n";
  data_checks_lines(r, tr.data_checks);
  r << "## Training\n\n"
    << "Protocol `" << enum_name(tr.protocol) << "`: " << tr.n_data << " data rows (" << tr.n_data_interior << " interior, "
    << tr.n_data_lateral << " on the lateral faces), " << tr.n_collocation << " collocation points; "
    << tr.adam_steps << " Adam + " << tr.lbfgs_steps << " L-BFGS steps, derivatives via " << enum_name(tr.derivatives) << ", "
    << enum_name(tr.dtype) << ", " << format_number(tr.train_s, 3) << " s (" << format_number(tr.steps_per_s, 3) << " steps/s). Final loss "
    << format_number(tr.final_loss, 3) << ".\n\n";
  errors_section(r, cfg, s);
  if (s.evaluate.states) states_section(r, cfg, s);
  if (s.evaluate.full_check) full_check_section(r, cfg, s);
  r << "## Plots\n\n";
  for (const auto& p : s.plots) r << "![" << p << "](" << p << ")\n\n";
  for (const auto& n : s.plot_notes) r << "- not drawn: " << n << "\n";
  return r.str();
}

namespace {

double get(const json& j, const char* a, const char* b) {
  if (j.contains(a) && j[a].contains(b) && j[a][b].is_number()) return j[a][b].get<double>();
  return NAN;
}

std::string show_value(const json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

// One plot per axis with numeric values: test error against the value; with
// two or more axes, one curve per combination of the other axes.
std::vector<std::string> sweep_plots(const RunDir& dir, const Experiment& ex, const json& points,
                                     const RunContext& ctx) {
  const bool safety = ex.base.problem.kind == reduction::ProblemKind::safety;
  std::vector<std::string> plots;
  for (size_t ai = 0; ai < ex.axes.size(); ++ai) {
    const auto& ax = ex.axes[ai];
    bool numeric = true;
    double lo = INFINITY, hi = -INFINITY;
    for (const auto& v : ax.values) {
      numeric &= v.is_number();
      if (v.is_number()) {
        lo = std::min(lo, v.get<double>());
        hi = std::max(hi, v.get<double>());
      }
    }
    if (!numeric) continue;
    std::map<std::string, Series> pinn, mc;
    for (size_t i = 0; i < ex.points.size(); ++i) {
      std::string rest;
      for (size_t j = 0; j < ex.axes.size(); ++j)
        if (j != ai)
          rest += (rest.empty() ? "" : ", ") + ex.points[i].assignment[j].first + "=" +
                  show_value(ex.points[i].assignment[j].second);
      double x = ex.points[i].assignment[ai].second.get<double>();
      auto& sp = pinn[rest];
      sp.title = "PINN" + (rest.empty() ? "" : " (" + rest + ")");
      sp.style = "linespoints pt 7 lw 2";
      sp.x.push_back(x);
      sp.y.push_back(points[i]["test"]["pct_err"].get<double>());
      if (points[i]["mc_test"].is_object()) {
        auto& sm = mc[rest];
        sm.title = "Monte Carlo data" + (rest.empty() ? "" : " (" + rest + ")");
        sm.style = "linespoints pt 2 dt 2";
        sm.x.push_back(x);
        sm.y.push_back(points[i]["mc_test"]["pct_err"].get<double>());
      }
    }
    PlotSpec spec;
    spec.title = ex.base.name + ": test error vs " + ax.key;
    spec.xlabel = ax.key;
    spec.ylabel = std::string("mean % error of ") + (safety ? "F" : "phi") + " at the test slice";
    spec.logx = lo > 0 && hi / lo >= 10;
    spec.logy = true;
    for (auto& [key, s] : pinn) spec.series.push_back(s);
    for (auto& [key, s] : mc) spec.series.push_back(s);
    std::string name = "sweep_" + slug_of(ax.key) + ".png";
    std::string why;
    if (render_png(spec, dir.file(name), &why))
      plots.push_back(name);
    else if (ctx.progress)
      *ctx.log << "plot " << name << " not drawn: " << why << "\n";
  }
  return plots;
}

std::string sweep_report_md(const Experiment& ex, const json& points, const std::vector<std::string>& plots,
                            bool any_states, uint64_t seed, double wall_s) {
  const bool safety = ex.base.problem.kind == reduction::ProblemKind::safety;
  std::ostringstream r;
  r << "# " << ex.base.name << ": sweep\n\n"
    << "Generated by `pirl run " << ex.base.source << "` on " << today_utc() << ", " << cpu_model_name() << ", seed "
    << seed << " for every point, scale `" << ex.scale << "`. Wall time " << format_duration(wall_s)
    << ".\n\n| point | test % error | test abs error |" << (safety ? "" : " test abs error of V |")
    << " MC data % error |" << (any_states ? " % error at states |" : "") << " train s | run |\n|---|---|---|"
    << (safety ? "" : "---|") << (any_states ? "---|" : "") << "---|---|---|\n";
  for (const auto& p : points) {
    r << "| " << p["label"].get<std::string>() << " | " << format_number(p["test"]["pct_err"].get<double>(), 3) << " | "
      << format_number(p["test"]["abs_err"].get<double>(), 3) << " | ";
    if (!safety) r << format_number(p["test"]["v_abs_err"].get<double>(), 3) << " | ";
    r << (p["mc_test"].is_object() ? format_number(p["mc_test"]["pct_err"].get<double>(), 3) : std::string("-")) << " | ";
    if (any_states)
      r << (p["states"].is_object() ? format_number(p["states"]["pct_err"].get<double>(), 3) : std::string("-")) << " | ";
    r << format_number(p["train_s"].get<double>(), 3) << " | [" << p["dir"].get<std::string>() << "]("
      << p["dir"].get<std::string>() << "/report.md) |\n";
  }
  r << "\n";
  for (const auto& p : plots) r << "![" << p << "](" << p << ")\n\n";
  return r.str();
}

}  // namespace

json write_sweep(const RunDir& dir, const Experiment& ex, const std::vector<json>& runs, const RunContext& ctx,
                 double wall_s) {
  json points = json::array();
  std::string csv = "point";
  for (const auto& ax : ex.axes) csv += "," + ax.key;
  // states_*: the end-to-end errors at states of the full system over all
  // test times (metrics.json's state_eval.all; nan without evaluate.states).
  csv += ",test_pct_err,test_abs_err,test_v_abs_err,mc_test_pct_err,mc_test_abs_err,states_pct_err,states_abs_err,"
         "train_s,wall_s\n";
  bool any_states = false;
  for (size_t i = 0; i < ex.points.size(); ++i) {
    const auto& p = ex.points[i];
    const json& m = runs[i];
    json values = json::object();
    for (const auto& [key, v] : p.assignment) values[key] = v;
    json row = {{"label", p.label},
                {"dir", p.slug},
                {"values", values},
                {"test", m["test"]},
                {"mc_test", m["mc"].contains("test") ? m["mc"]["test"] : json()},
                {"states", m.contains("state_eval") ? m["state_eval"]["all"] : json()},
                {"train_s", m["train_s"]},
                {"wall_s", m["wall_s"]}};
    points.push_back(row);
    csv += p.slug;
    for (const auto& [key, v] : p.assignment) csv += "," + show_value(v);
    any_states |= row["states"].is_object();
    char buf[320];
    std::snprintf(buf, sizeof buf, ",%.8g,%.8g,%.8g,%.8g,%.8g,%.8g,%.8g,%.4g,%.4g\n", get(m, "test", "pct_err"),
                  get(m, "test", "abs_err"), get(m, "test", "v_abs_err"), get(m["mc"], "test", "pct_err"),
                  get(m["mc"], "test", "abs_err"), get(row, "states", "pct_err"), get(row, "states", "abs_err"),
                  m["train_s"].get<double>(), m["wall_s"].get<double>());
    csv += buf;
  }
  dir.write_text("sweep.csv", csv);
  const auto plots = sweep_plots(dir, ex, points, ctx);
  json axes = json::array();
  for (const auto& ax : ex.axes) axes.push_back({{"key", ax.key}, {"values", ax.values}});
  json metrics = {{"name", ex.base.name}, {"scale", ex.scale}, {"sweep", axes},
                  {"points", points},     {"plots", plots},   {"wall_s", wall_s}};
  dir.write_text("report.md", sweep_report_md(ex, points, plots, any_states, ctx.seed, wall_s));
  dir.write_json("metrics.json", metrics);
  return metrics;
}

}  // namespace pirl::io
