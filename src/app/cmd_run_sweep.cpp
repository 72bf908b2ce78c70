// pirl run on a config with a "sweep": one pipeline run per point, then a
// comparison of the points (sweep.csv, metrics.json, error-vs-value plots,
// report.md). Every point uses the same seed, so the points differ only in
// the swept keys (common random numbers).
#include <cmath>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>

#include "app/commands.hpp"
#include "core/error.hpp"
#include "core/machine.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "io/plot.hpp"

namespace pirl::app {

namespace {

std::string num(double v, int prec = 4) {
  std::ostringstream s;
  s << std::setprecision(prec) << v;
  return s.str();
}

double get(const nlohmann::json& j, const char* a, const char* b) {
  if (j.contains(a) && j[a].contains(b) && j[a][b].is_number()) return j[a][b].get<double>();
  return NAN;
}

std::string show_value(const nlohmann::json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

}  // namespace

int run_sweep(const CommandArgs& a, const io::Experiment& ex, const io::RunDir& dir) {
  Stopwatch total;
  const bool safety = ex.base.problem.kind == reduction::ProblemKind::safety;
  std::ostream& log = std::cerr;
  if (!a.quiet)
    log << "sweep " << ex.base.name << ": " << ex.points.size() << " points over";
  for (const auto& ax : ex.axes)
    if (!a.quiet) log << " " << ax.key << " (" << ax.values.size() << ")";
  if (!a.quiet) log << "\n";

  nlohmann::json resolved = ex.base.resolved;
  dir.write_resolved_config(resolved, a.command, a.seed, a.threads);

  nlohmann::json points = nlohmann::json::array();
  std::string csv = "point";
  for (const auto& ax : ex.axes) csv += "," + ax.key;
  // states_*: the end-to-end errors at states of the full system over all
  // test times (metrics.json's state_eval.all; nan without evaluate.states).
  csv += ",test_pct_err,test_abs_err,test_v_abs_err,mc_test_pct_err,mc_test_abs_err,states_pct_err,states_abs_err,"
         "train_s,wall_s\n";
  bool any_states = false;
  for (size_t i = 0; i < ex.points.size(); ++i) {
    const auto& p = ex.points[i];
    if (!a.quiet) log << "\n=== sweep point " << i + 1 << "/" << ex.points.size() << ": " << p.label << "\n";
    io::RunDir sub(dir.path() / p.slug);
    nlohmann::json m = run_experiment(a, p.config, sub);
    nlohmann::json values = nlohmann::json::object();
    for (const auto& [k, v] : p.assignment) values[k] = v;
    nlohmann::json row = {{"label", p.label},
                          {"dir", p.slug},
                          {"values", values},
                          {"test", m["test"]},
                          {"mc_test", m["mc"].contains("test") ? m["mc"]["test"] : nlohmann::json()},
                          {"states", m.contains("state_eval") ? m["state_eval"]["all"] : nlohmann::json()},
                          {"train_s", m["train_s"]},
                          {"wall_s", m["wall_s"]}};
    points.push_back(row);
    csv += p.slug;
    for (const auto& [k, v] : p.assignment) csv += "," + show_value(v);
    any_states |= row["states"].is_object();
    char buf[320];
    std::snprintf(buf, sizeof buf, ",%.8g,%.8g,%.8g,%.8g,%.8g,%.8g,%.8g,%.4g,%.4g\n", get(m, "test", "pct_err"),
                  get(m, "test", "abs_err"), get(m, "test", "v_abs_err"), get(m["mc"], "test", "pct_err"),
                  get(m["mc"], "test", "abs_err"), get(row, "states", "pct_err"),
                  get(row, "states", "abs_err"), m["train_s"].get<double>(), m["wall_s"].get<double>());
    csv += buf;
  }
  dir.write_text("sweep.csv", csv);

  // One plot per axis with numeric values: test error against the value; with
  // two or more axes, one curve per combination of the other axes.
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
    std::map<std::string, io::Series> pinn, mc;
    for (size_t i = 0; i < ex.points.size(); ++i) {
      std::string rest;
      for (size_t j = 0; j < ex.axes.size(); ++j)
        if (j != ai) rest += (rest.empty() ? "" : ", ") + ex.points[i].assignment[j].first + "=" +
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
    io::PlotSpec spec;
    spec.title = ex.base.name + ": test error vs " + ax.key;
    spec.xlabel = ax.key;
    spec.ylabel = std::string("mean % error of ") + (safety ? "F" : "phi") + " at the test slice";
    spec.logx = lo > 0 && hi / lo >= 10;
    spec.logy = true;
    for (auto& [k, s] : pinn) spec.series.push_back(s);
    for (auto& [k, s] : mc) spec.series.push_back(s);
    std::string name = "sweep_" + io::slug_of(ax.key) + ".png";
    std::string why;
    if (io::render_png(spec, dir.file(name), &why))
      plots.push_back(name);
    else if (!a.quiet)
      log << "plot " << name << " not drawn: " << why << "\n";
  }

  nlohmann::json axes = nlohmann::json::array();
  for (const auto& ax : ex.axes) axes.push_back({{"key", ax.key}, {"values", ax.values}});
  nlohmann::json metrics = {{"name", ex.base.name}, {"scale", ex.scale}, {"sweep", axes},
                            {"points", points},     {"plots", plots},   {"wall_s", total.seconds()}};

  std::ostringstream r;
  r << "# " << ex.base.name << ": sweep\n\n"
    << "Generated by `pirl run " << ex.base.source << "` on " << today_utc() << ", " << cpu_model_name() << ", seed "
    << a.seed << " for every point, scale `" << ex.scale << "`. Wall time " << format_duration(total.seconds())
    << ".\n\n| point | test % error | test abs error |" << (safety ? "" : " test abs error of V |")
    << " MC data % error |" << (any_states ? " % error at states |" : "") << " train s | run |\n|---|---|---|"
    << (safety ? "" : "---|") << (any_states ? "---|" : "") << "---|---|---|\n";
  for (const auto& p : points) {
    r << "| " << p["label"].get<std::string>() << " | " << num(p["test"]["pct_err"].get<double>(), 3) << " | "
      << num(p["test"]["abs_err"].get<double>(), 3) << " | ";
    if (!safety) r << num(p["test"]["v_abs_err"].get<double>(), 3) << " | ";
    r << (p["mc_test"].is_object() ? num(p["mc_test"]["pct_err"].get<double>(), 3) : std::string("-")) << " | ";
    if (any_states)
      r << (p["states"].is_object() ? num(p["states"]["pct_err"].get<double>(), 3) : std::string("-")) << " | ";
    r << num(p["train_s"].get<double>(), 3) << " | [" << p["dir"].get<std::string>() << "]("
      << p["dir"].get<std::string>() << "/report.md) |\n";
  }
  r << "\n";
  for (const auto& p : plots) r << "![" << p << "](" << p << ")\n\n";
  dir.write_text("report.md", r.str());
  dir.write_json("metrics.json", metrics);
  std::cout << "sweep " << ex.base.name << ": " << points.size() << " points, " << format_duration(total.seconds())
            << "\nwrote " << dir.path().string() << "/{sweep.csv,metrics.json,report.md,sweep_*.png,<point>/}\n";
  return 0;
}

}  // namespace pirl::app
