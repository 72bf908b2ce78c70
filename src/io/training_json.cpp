#include "io/training_json.hpp"

namespace pirl::io {

nlohmann::json to_json(const training::SliceError& s) {
  return {{"t", s.t},           {"points", s.points},   {"abs_err", s.abs_err},
          {"pct_err", s.pct_err}, {"v_abs_err", s.v_abs_err}, {"max_abs_err", s.max_abs_err}};
}

nlohmann::json to_json(const training::TrainSummary& s) {
  return {{"seed", s.seed},
          {"output", enum_name(s.output)},
          {"residual", enum_name(s.residual)},
          {"data_loss", enum_name(s.data_loss)},
          {"protocol", enum_name(s.protocol)},
          {"dtype", enum_name(s.dtype)},
          {"derivatives", enum_name(s.derivatives)},
          {"adam_steps", s.adam_steps},
          {"lbfgs_steps", s.lbfgs_steps},
          {"n_collocation", s.n_collocation},
          {"ranks", s.ranks},
          {"n_data", s.n_data},
          {"n_data_interior", s.n_data_interior},
          {"n_data_lateral", s.n_data_lateral},
          {"parameters", s.parameters},
          {"steps_done", s.steps_done},
          {"resumed_from", s.resumed_from},
          {"termination", enum_name(s.termination)},
          {"final_loss", s.final_loss},
          {"final_pde", s.final_pde},
          {"final_data", s.final_data},
          {"train_s", s.train_s},
          {"steps_per_s", s.steps_per_s}};
}

nlohmann::json train_metrics_json(const training::TrainSummary& s, const training::EvalSummary& e) {
  nlohmann::json j;
  j["test"] = to_json(e.test);
  j["test_unseen"] = to_json(e.test_unseen);
  j["slices"] = nlohmann::json::array();
  for (const auto& sl : e.slices) j["slices"].push_back(to_json(sl));
  j["train_s"] = s.train_s;
  j["steps_per_s"] = s.steps_per_s;
  j["train"] = to_json(s);
  j["data_checks"] = to_json(s.data_checks);
  return j;
}

nlohmann::json to_json(const training::DataCheckReport& c) {
  nlohmann::json findings = nlohmann::json::array();
  for (const auto& f : c.findings)
    findings.push_back({{"check", f.check}, {"rows", f.rows}, {"first", f.first}, {"message", f.message}});
  const auto& g = c.coverage;
  return {{"ok", c.ok()},
          {"rows", c.rows},
          {"checks", c.checks},
          {"findings", findings},
          {"coverage",
           {{"grid_times", g.grid_times}, {"times_with_rows", g.times_with_rows}, {"grid_points", g.grid_points},
            {"covered", g.covered}, {"off_grid_rows", g.off_grid_rows}}}};
}

nlohmann::json to_json(const training::FullCheckSummary& s) {
  return {{"states", s.states},         {"paths", s.paths},
          {"rows", int64_t(s.rows.size())}, {"abs_err", s.abs_err},
          {"pct_err", s.pct_err},       {"within_3se", s.within_3se},
          {"max_rel_se", s.max_rel_se}, {"median_rel_se", s.median_rel_se},
          {"max_abs_se", s.max_abs_se}, {"wall_s", s.wall_s},
          {"seed", s.seed}};
}

nlohmann::json to_json(const training::StateEvalSummary& s) {
  nlohmann::json sl = nlohmann::json::array();
  for (const auto& e : s.slices) sl.push_back(to_json(e));
  nlohmann::json all = to_json(s.all);
  all.erase("t");
  return {{"states", s.states},
          {"outside_field_box", s.outside_field_box},
          {"truth", {{"method", s.truth_method}, {"exact", s.truth_exact}, {"features", s.truth_features}}},
          {"slices", sl},
          {"test", s.slices.empty() ? nlohmann::json() : to_json(s.slices.front())},
          {"all", all},
          {"seed", s.seed}};
}

}  // namespace pirl::io
