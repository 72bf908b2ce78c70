// The pipeline's stages on a tiny value-3d config: each against the library
// call it composes, and pipeline::run in memory against the same run with a
// run directory.
#include <cmath>

#include <gtest/gtest.h>

#include "core/context.hpp"
#include "io/config.hpp"
#include "io/run_report.hpp"
#include "pipeline/run.hpp"
#include "pipeline/stages.hpp"
#include "sampling/start_points.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

io::ExperimentConfig tiny(nlohmann::json patch = nlohmann::json::object()) {
  auto j = test::read_json(test::source_path("tests/data/configs/train_ok.json"));
  j.merge_patch(patch);
  return io::parse_config(j, "tiny.json");
}

RunContext quiet_context(uint64_t seed = 3) {
  RunContext ctx;
  ctx.seed = seed;
  ctx.progress = false;
  static std::ostringstream sink;
  ctx.log = &sink;
  return ctx;
}

TEST(PipelineStages, DomainIsTheConfigsGridAndTheReducedModel) {
  const auto cfg = tiny();
  const auto ctx = quiet_context();
  const io::Problem p = pipeline::reduce(cfg, ctx);
  const training::Domain d = pipeline::domain(cfg, p.model());
  EXPECT_EQ(d.k(), 2);
  EXPECT_DOUBLE_EQ(d.T, 1.5);
  EXPECT_EQ(d.xi_axes, cfg.grid.xi);
  EXPECT_EQ(d.t_axis, cfg.grid.t);
  EXPECT_EQ(d.test_t, cfg.evaluate.test_t);
  EXPECT_EQ(d.model.k(), 2);
  EXPECT_TRUE(d.model.exact);
}

TEST(PipelineStages, SimulateDispatchesToTheReducedAndTheFullSampler) {
  auto cfg = tiny();
  const auto ctx = quiet_context();
  const io::Problem p = pipeline::reduce(cfg, ctx);
  const auto starts = sampling::tensor_grid(cfg.grid.xi);

  sampling::SimulateOptions so = cfg.simulate;
  so.mode = sampling::SimulateOptions::Mode::reduced;
  sampling::SamplerSummary s;
  const auto d = pipeline::simulate(cfg, p, so, ctx, &s);
  const auto direct = sampling::simulate_reduced(p.model(), cfg.problem.kind, cfg.problem.T, starts, cfg.grid.t, so, ctx);
  EXPECT_EQ(s.sampler, "reduced");
  ASSERT_EQ(d.rows.size(), starts.size() * cfg.grid.t.size());
  ASSERT_EQ(d.rows.size(), direct.rows.size());
  for (size_t i = 0; i < d.rows.size(); ++i) EXPECT_EQ(d.rows[i].value, direct.rows[i].value) << i;

  so.mode = sampling::SimulateOptions::Mode::full;
  const auto f = pipeline::simulate(cfg, p, so, ctx, &s);
  EXPECT_EQ(s.sampler, "full");
  EXPECT_EQ(f.rows.size(), d.rows.size());
  // Explicit full states replace the lifted grid.
  so.states = {Eigen::Vector3d(0.5, 0.7, 1.2)};
  const auto one = pipeline::simulate(cfg, p, so, ctx, &s);
  EXPECT_EQ(one.rows.size(), cfg.grid.t.size());
  EXPECT_DOUBLE_EQ(one.rows[0].xi[0], 1.2);
  EXPECT_DOUBLE_EQ(one.rows[0].xi[1], 1.2);
}

TEST(PipelineStages, ExactDatasetIsTheReferenceOnTheGrid) {
  const auto cfg = tiny();
  const auto ctx = quiet_context();
  const io::Problem p = pipeline::reduce(cfg, ctx);
  const auto exact = pipeline::reference(cfg, p.model());
  EXPECT_EQ(exact->method(), "riccati");
  const auto d = pipeline::exact_dataset(cfg, *exact);
  ASSERT_EQ(d.rows.size(), sampling::tensor_grid(cfg.grid.xi).size() * cfg.grid.t.size());
  for (const auto& r : d.rows) {
    const Eigen::Vector2d xi(r.xi[0], r.xi[1]);
    EXPECT_DOUBLE_EQ(r.value, exact->value(xi, r.t));
    EXPECT_DOUBLE_EQ(r.log_value, -exact->cost_to_go(xi, r.t));
    EXPECT_DOUBLE_EQ(r.horizon, cfg.problem.T - r.t);
  }
}

TEST(PipelineRun, InMemoryRunEqualsTheRunWithARunDirectory) {
  const auto cfg = tiny({{"train", {{"adam_steps", 30}}}});
  const auto ctx = quiet_context();
  const io::RunSummary mem = pipeline::run(cfg, ctx);  // nothing written
  const auto dir_path = test::fresh_dir("pipeline_run");
  const io::RunDir dir(dir_path);
  pipeline::RunOptions opt;
  opt.dir = &dir;
  nlohmann::json seen;
  opt.on_done = [&](const io::ExperimentConfig&, const nlohmann::json& m, const std::filesystem::path&) { seen = m; };
  const io::RunSummary disk = pipeline::run(cfg, ctx, opt);
  EXPECT_EQ(mem.train.final_loss, disk.train.final_loss);
  EXPECT_EQ(mem.evaluate.grid.test.pct_err, disk.evaluate.grid.test.pct_err);
  EXPECT_TRUE(std::isfinite(mem.evaluate.grid.test.pct_err));
  ASSERT_TRUE(mem.evaluate.mc_test.has_value());
  EXPECT_EQ(mem.evaluate.mc_test->pct_err, disk.evaluate.mc_test->pct_err);
  EXPECT_EQ(mem.simulate.sampler.paths, 64 * 16);
  EXPECT_TRUE(mem.plots.empty());  // plots need a directory
  // The metrics written are to_json of the summary, handed to on_done.
  const auto written = test::read_json(dir_path / "metrics.json");
  EXPECT_EQ(written, seen);
  EXPECT_EQ(written["test"]["pct_err"].get<double>(), disk.evaluate.grid.test.pct_err);
  EXPECT_EQ(written["reference"]["method"], "riccati");
  EXPECT_EQ(written["simulate"]["sampler"], "reduced");
  for (const char* f : {"reduced_model.json", "reference.csv", "dataset.csv", "model.pt", "report.md"})
    EXPECT_TRUE(std::filesystem::exists(dir_path / f)) << f;
}

}  // namespace
}  // namespace pirl
