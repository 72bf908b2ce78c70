#include "io/control_report.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <sstream>

#include "core/format.hpp"
#include "io/plot.hpp"
#include "io/training_json.hpp"

namespace pirl::io {

namespace {

using json = nlohmann::json;

std::vector<double> vec(const Eigen::VectorXd& v) { return std::vector<double>(v.data(), v.data() + v.size()); }

json stats_json(const control::CostStats& s) {
  return {{"mean", s.mean}, {"se", s.se}, {"sd", s.sd}, {"rollouts", s.n}};
}

json curve_json(const control::RefineCurve& c) {
  return {{"sampler", c.sampler},     {"rollouts", c.rollouts},       {"rmse", c.rmse},
          {"bias", c.bias},           {"sd", c.sd},                   {"rmse_cv", c.rmse_cv},
          {"bias_cv", c.bias_cv},     {"sd_cv", c.sd_cv},             {"sigma2", c.sigma2},
          {"sigma2_cv", c.sigma2_cv}, {"ess_fraction", c.ess_fraction}, {"total_rollouts", c.total_rollouts},
          {"wall_s", c.wall_s},
          {"s_per_rollout", c.total_rollouts ? c.wall_s / double(c.total_rollouts) : 0.0}};
}

json fixed_error_json(const std::vector<control::FixedErrorPoint>& pts) {
  json a = json::array();
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  for (const auto& p : pts)
    a.push_back({{"eps", p.eps}, {"is_rollouts", p.is_n}, {"naive_rollouts", num(p.naive_n)},
                 {"rollouts_ratio", num(p.ratio)}, {"naive_rollouts_fit", num(p.naive_n_fit)},
                 {"rollouts_ratio_fit", num(p.ratio_fit)}, {"how", p.how}});
  return a;
}

json model_json(const ControlModelSummary& m) {
  json out;
  if (m.source == ModelSource::none) {
    out = {{"source", "none"}};
  } else if (m.source == ModelSource::train) {
    const auto& ss = m.sampler;
    out = {{"source", "train"}, {"path", m.path},
           {"simulate", {{"sampler", ss.sampler}, {"paths_per_start", ss.paths_per_start}, {"starts", ss.starts},
                         {"dt_sim", ss.dt_sim}, {"wall_s", m.simulate_s}}}};
    out["train"] = m.eval ? train_metrics_json(m.train, *m.eval) : to_json(m.train);
    out["wall_s"] = m.wall_s;
  } else {
    out = {{"source", "file"}, {"path", m.path}, {"describe", m.describe}};
  }
  if (m.log_space) out["log_space"] = *m.log_space;
  return out;
}

const control::RolloutSet* find_set(const ControlSummary& s, const std::string& name) {
  for (const auto& set : s.closed_loop.sets)
    if (set.controller == name) return &set;
  return nullptr;
}

void put_gap(json& j, const std::string& key, const control::PairedGap& g) {
  j[key] = g.pct;
  j[key + "_se"] = g.pct_se;
}

// The mean cost per controller, their paired gaps, and per initial state.
void cost_json(const ControlSummary& s, json& metrics) {
  json cost = json::object();
  for (const auto& set : s.closed_loop.sets) cost[set.controller] = stats_json(control::cost_stats(set.cost));
  const auto *sp = find_set(s, "pinn"), *so = find_set(s, "optimal"), *sz = find_set(s, "zero");
  if (sp && so) {
    auto g = control::paired_gap(sp->cost, so->cost);
    put_gap(cost, "pinn_gap_pct", g);
    cost["pinn_excess"] = {{"mean", g.diff}, {"se", g.diff_se}};
  }
  if (sz && so) put_gap(cost, "zero_gap_pct", control::paired_gap(sz->cost, so->cost));
  if (sp && sz) put_gap(cost, "pinn_vs_zero_pct", control::paired_gap(sp->cost, sz->cost));
  json per_state = json::array();
  double v_mean = 0.0;
  for (size_t q = 0; q < s.states.size(); ++q) {
    json st = {{"features", vec(s.states[q].features)}};
    if (s.states[q].riccati_value) {
      const double v = *s.states[q].riccati_value;
      st["riccati_value"] = v;
      v_mean += v / double(s.states.size());
    }
    for (const auto& set : s.closed_loop.sets) st[set.controller] = stats_json(control::cost_stats({set.cost[q]}));
    if (sp && so) put_gap(st, "pinn_gap_pct", control::paired_gap({sp->cost[q]}, {so->cost[q]}));
    per_state.push_back(st);
  }
  if (so) {
    cost["riccati_value"] = v_mean;
    const double se = cost["optimal"]["se"].get<double>();
    cost["optimal_minus_riccati"] = {{"diff", cost["optimal"]["mean"].get<double>() - v_mean}, {"se", se}};
  }
  metrics["cost"] = cost;
  metrics["per_state"] = per_state;
}

json closed_loop_json(const ControlSummary& s) {
  json control_s = json::object(), visited = json::object();
  for (const auto& set : s.closed_loop.sets) {
    control_s[set.controller] = set.control_s;
    visited[set.controller] = {{"xi_min", vec(set.xi_min)}, {"xi_max", vec(set.xi_max)},
                               {"outside_grid_fraction", set.outside_fraction}};
  }
  const auto& cs = s.closed_loop.summary;
  return {{"states", cs.states}, {"rollouts", cs.rollouts}, {"steps", cs.steps},     {"dt", cs.dt},
          {"t0", cs.t0},         {"T", cs.T},               {"block", s.block},      {"seed", cs.seed},
          {"threads", cs.threads}, {"wall_s", cs.wall_s},   {"control_s", control_s}, {"visited", visited}};
}

json refine_json(const ControlSummary& s) {
  if (s.refine_skipped) return {{"skipped", *s.refine_skipped}};
  if (!s.refine_ran) return json::object();
  json states = json::array();
  double min_ratio = INFINITY, min_ratio_cv = INFINITY;
  for (const auto& q : s.refine) {
    const auto& r = q.result;
    min_ratio = std::min(min_ratio, r.variance_ratio);
    min_ratio_cv = std::min(min_ratio_cv, r.variance_ratio_cv);
    states.push_back({{"state", q.state},
                      {"features", vec(r.xi)},
                      {"t", r.t},
                      {"window", r.window},
                      {"steps", r.steps},
                      {"exact_v", vec(r.exact)},
                      {"pinn_v", vec(r.guide)},
                      {"pinn_v_err", r.guide_err},
                      {"naive", curve_json(r.naive)},
                      {"importance", curve_json(r.importance)},
                      {"variance_ratio", r.variance_ratio},
                      {"variance_ratio_cv", r.variance_ratio_cv},
                      {"fixed_error", fixed_error_json(r.fixed_error)},
                      {"fixed_error_cv", fixed_error_json(r.fixed_error_cv)}});
  }
  return {{"states", states}, {"variance_ratio_min", min_ratio}, {"variance_ratio_cv_min", min_ratio_cv}};
}

}  // namespace

json to_json(const ControlSummary& s) {
  json metrics;
  metrics["model"] = model_json(s.model);
  cost_json(s, metrics);
  metrics["closed_loop"] = closed_loop_json(s);
  metrics["costs"] = s.costs;
  metrics["notes"] = s.notes;
  metrics["refine"] = refine_json(s);
  metrics["plots"] = s.plots;
  metrics["plot_notes"] = s.plot_notes;
  metrics["machine"] = s.machine;
  metrics["wall_s"] = s.wall_s;
  return metrics;
}

std::string control_costs_csv(const ControlSummary& s) {
  std::ostringstream csv;
  csv.precision(10);
  csv << "state,rollout";
  for (const auto& set : s.closed_loop.sets) csv << "," << set.controller;
  csv << "\n";
  for (size_t q = 0; q < s.states.size(); ++q)
    for (int64_t i = 0; i < s.rollouts; ++i) {
      csv << q << "," << i;
      for (const auto& set : s.closed_loop.sets) csv << "," << set.cost[q][size_t(i)];
      csv << "\n";
    }
  return csv.str();
}

namespace {

// gnuplot style of a controller's curves; the PINN is dashed, as it usually
// lies on top of the optimal controller's.
std::string style(const std::string& kind, const std::string& controller) {
  const char* c = controller == "pinn" ? "#1f77b4" : controller == "optimal" ? "#2ca02c" : "#d62728";
  return kind + " lc rgb '" + c + "'" + (controller == "pinn" ? " dt 2" : "");
}

PlotSpec cost_histogram(const ExperimentConfig& cfg, const ControlSummary& s) {
  const auto& sets = s.closed_loop.sets;
  std::vector<double> all;
  for (const auto& set : sets)
    for (const auto& c : set.cost) all.insert(all.end(), c.begin(), c.end());
  std::sort(all.begin(), all.end());
  const double lo = all.front(), hi = all[size_t(0.995 * double(all.size() - 1))];
  const int bins = int(cfg.control.histogram_bins);
  const double w = (hi - lo) / bins > 0 ? (hi - lo) / bins : 1.0;
  PlotSpec spec;
  spec.title = cfg.name + ": realised cost per rollout (" + std::to_string(s.rollouts) + " rollouts x " +
               std::to_string(s.states.size()) + " state(s); top 0.5% not shown)";
  spec.xlabel = "cost";
  spec.ylabel = "density";
  for (auto it = sets.rbegin(); it != sets.rend(); ++it) {
    const auto& set = *it;
    std::vector<double> count(size_t(bins), 0.0);
    double total_n = 0;
    for (const auto& c : set.cost)
      for (double v : c) {
        total_n += 1;
        const int b = int(std::floor((v - lo) / w));
        if (b >= 0 && b < bins) count[size_t(b)] += 1;
      }
    Series se;
    auto st = control::cost_stats(set.cost);
    se.title = set.controller + " (mean " + format_number(st.mean) + " +- " + format_number(st.se, 2) + ")";
    se.style = style("histeps lw 2", set.controller);
    for (int b = 0; b < bins; ++b) {
      se.x.push_back(lo + (b + 0.5) * w);
      se.y.push_back(count[size_t(b)] / (total_n * w));
    }
    spec.series.push_back(se);
  }
  return spec;
}

PlotSpec trajectories(const ExperimentConfig& cfg, const ControlSummary& s, int i) {
  const double t0 = cfg.problem.T - cfg.control.horizon, dt = cfg.control.dt;
  PlotSpec spec;
  spec.title = cfg.name + ": xi_" + std::to_string(i + 1) + "(t) of sample rollouts from state 0 (same noise per rollout)";
  spec.xlabel = "t";
  spec.ylabel = "xi_" + std::to_string(i + 1);
  const auto& sets = s.closed_loop.sets;
  for (auto it = sets.rbegin(); it != sets.rend(); ++it) {  // the PINN drawn last, on top
    const auto& set = *it;
    for (size_t p = 0; p < set.paths.size(); ++p) {
      Series se;
      se.title = p == 0 ? set.controller : "";
      se.style = style("lines lw 1", set.controller);
      for (Eigen::Index j = 0; j < set.paths[p].cols(); ++j) {
        se.x.push_back(t0 + double(j) * dt);
        se.y.push_back(set.paths[p](i, j));
      }
      spec.series.push_back(se);
    }
  }
  return spec;
}

PlotSpec refine_error(const ExperimentConfig& cfg, const ControlRefineState& q) {
  const auto& r = q.result;
  PlotSpec spec;
  spec.title = cfg.name + ": error of u* estimates at state " + std::to_string(q.state) + " (t = " + format_number(r.t) +
               ", window " + format_number(r.window) + "), RMSE over " + std::to_string(cfg.control.refine.replications) +
               " replications";
  spec.xlabel = "rollouts N";
  spec.ylabel = "RMSE |v - v*| (whitened feature coordinates)";
  spec.logx = spec.logy = true;
  auto series = [&](const std::string& title, const std::vector<int64_t>& n, const std::vector<double>& e,
                    const std::string& style) {
    Series se{title, {}, {}, {}, style};
    for (size_t i = 0; i < n.size(); ++i) {
      se.x.push_back(double(n[i]));
      se.y.push_back(e[i]);
    }
    spec.series.push_back(se);
  };
  series("naive path integral (u = 0)", r.naive.rollouts, r.naive.rmse, "linespoints pt 7 lw 2 lc rgb '#d62728'");
  series("importance sampling (u = PINN)", r.importance.rollouts, r.importance.rmse,
         "linespoints pt 7 lw 2 lc rgb '#1f77b4'");
  series("naive + control variate", r.naive.rollouts, r.naive.rmse_cv, "linespoints pt 6 dt 2 lc rgb '#d62728'");
  series("importance + control variate", r.importance.rollouts, r.importance.rmse_cv,
         "linespoints pt 6 dt 2 lc rgb '#1f77b4'");
  const double n_lo = double(std::min(r.naive.rollouts.front(), r.importance.rollouts.front()));
  const double n_hi = double(std::max(r.naive.rollouts.back(), r.importance.rollouts.back()));
  if (r.guide_err > 0)
    spec.series.push_back({"PINN control alone", {n_lo, n_hi}, {r.guide_err, r.guide_err}, {}, "lines dt 3 lc rgb '#555555'"});
  return spec;
}

}  // namespace

void plot_control(const RunDir& dir, const ExperimentConfig& cfg, ControlSummary& s) {
  auto plot = [&](const PlotSpec& spec, const std::string& name) {
    std::string w;
    if (render_png(spec, dir.file(name), &w))
      s.plots.push_back(name);
    else
      s.plot_notes.push_back(name + ": " + w);
  };
  plot(cost_histogram(cfg, s), "cost_hist.png");
  for (int i = 0; i < cfg.k() && i < 4; ++i) {
    PlotSpec spec = trajectories(cfg, s, i);
    if (!spec.series.empty()) plot(spec, "trajectories_xi" + std::to_string(i + 1) + ".png");
  }
  if (!s.refine.empty()) plot(refine_error(cfg, s.refine.front()), "refine_error.png");
}

}  // namespace pirl::io
