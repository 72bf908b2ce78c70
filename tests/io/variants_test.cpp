// Config variants: every experiment config (and every sweep point, at both
// scales) validates; sweeps expand to the Cartesian product; scales apply
// under explicit --set values; "base" chains merge.
#include <filesystem>
#include <set>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "io/variants.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

using nlohmann::json;

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Variants, EveryExperimentConfigValidatesAtEveryScale) {
  int configs = 0;
  for (const auto& entry : std::filesystem::directory_iterator(test::source_path("experiments"))) {
    if (entry.path().extension() != ".json" || entry.path().filename() == "suite.json") continue;
    for (const char* scale : {"full", "smoke"}) {
      SCOPED_TRACE(entry.path().string() + " at scale " + scale);
      io::Experiment ex = io::load_experiment(entry.path().string(), {std::string("scale=") + scale});
      EXPECT_EQ(ex.scale, scale);
      EXPECT_GE(ex.base.k(), 1);
      for (const auto& p : ex.points) EXPECT_EQ(p.config.resolved["sweep_point"], p.label);
    }
    ++configs;
  }
  EXPECT_GE(configs, 9);
}

TEST(Variants, ProductIsCartesianLastAxisFastest) {
  std::vector<io::SweepAxis> axes = {{"a", {1, 2}}, {"b.c", {"x", "y", "z"}}};
  auto pts = io::expand_product(axes);
  ASSERT_EQ(pts.size(), 6u);
  EXPECT_EQ(io::label_of(pts[0]), "a=1,b.c=x");
  EXPECT_EQ(io::label_of(pts[1]), "a=1,b.c=y");
  EXPECT_EQ(io::label_of(pts[3]), "a=2,b.c=x");
  EXPECT_EQ(io::label_of(pts[5]), "a=2,b.c=z");
  std::set<std::string> labels;
  for (const auto& p : pts) labels.insert(io::label_of(p));
  EXPECT_EQ(labels.size(), 6u);
  EXPECT_EQ(io::slug_of("train.hidden=[64,64]"), "train.hidden=_64_64_");
}

TEST(Variants, SweepPointsCarryTheirValues) {
  auto dir = test::fresh_dir("variants_sweep");
  json j = test::read_json(test::source_path("experiments/value_3d_code.json"));
  j["sweep"] = {{"train.adam_steps", {100, 200}}, {"train.lr", {1e-3, 3e-3}}};
  auto path = test::write_config(dir, "s.json", j);
  io::Experiment ex = io::load_experiment(path);
  ASSERT_EQ(ex.points.size(), 4u);
  EXPECT_EQ(ex.points[2].config.train.adam_steps, 200);
  EXPECT_DOUBLE_EQ(ex.points[2].config.train.lr, 1e-3);
  EXPECT_DOUBLE_EQ(ex.points[3].config.train.lr, 3e-3);
  EXPECT_EQ(ex.base.train.adam_steps, 6000);  // the base keeps the file's value
  // An explicit --set pins a swept key: that axis disappears.
  io::Experiment pinned = io::load_experiment(path, {"train.adam_steps=7"});
  ASSERT_EQ(pinned.points.size(), 2u);
  EXPECT_EQ(pinned.points[0].config.train.adam_steps, 7);
  // A bad value anywhere in the sweep fails at load time, naming the point.
  j["sweep"] = {{"train.adam_steps", {100, -5}}};
  path = test::write_config(dir, "bad.json", j);
  std::string msg = message_of([&] { io::load_experiment(path); });
  EXPECT_NE(msg.find("sweep point train.adam_steps=-5"), std::string::npos) << msg;
  EXPECT_NE(msg.find("train.adam_steps"), std::string::npos) << msg;
  j["sweep"] = {{"train.adam_steps", json::array()}};
  path = test::write_config(dir, "empty.json", j);
  msg = message_of([&] { io::load_experiment(path); });
  EXPECT_EQ(msg.rfind("sweep.train.adam_steps: expected a non-empty array", 0), 0u) << msg;
}

// A swept value may carry settings of its own ({"value": v, "with": {...}}):
// they apply to its points only, the label names the value alone, --set and
// the scale win over them, and bad or conflicting settings are located
// input errors.
TEST(Variants, SweptValuesCarryTheirOwnSettings) {
  auto dir = test::fresh_dir("variants_with");
  json j = test::read_json(test::source_path("experiments/value_3d_code.json"));
  j["sweep"] = {{"train.lr", {1e-3, {{"value", 3e-3}, {"with", {{"train.adam_steps", 100}, {"train.collocation", 70}}}}}},
                {"train.w_pde", {5, 6}}};
  auto path = test::write_config(dir, "w.json", j);
  io::Experiment ex = io::load_experiment(path);
  ASSERT_EQ(ex.points.size(), 4u);
  EXPECT_EQ(ex.points[0].label, "train.lr=0.001,train.w_pde=5");
  EXPECT_EQ(ex.points[3].label, "train.lr=0.003,train.w_pde=6");
  EXPECT_TRUE(ex.points[1].with.empty());
  EXPECT_EQ(ex.points[1].config.train.adam_steps, 6000);  // the file's value
  for (size_t i : {2u, 3u}) {
    const auto& p = ex.points[i];
    EXPECT_DOUBLE_EQ(p.config.train.lr, 3e-3);
    EXPECT_EQ(p.config.train.adam_steps, 100);
    EXPECT_EQ(p.config.train.collocation, 70);
    ASSERT_EQ(p.with.size(), 2u);
    EXPECT_EQ(p.with[0].first, "train.adam_steps");
    EXPECT_EQ(p.config.resolved["train"]["adam_steps"], 100);
  }
  EXPECT_DOUBLE_EQ(ex.points[3].config.train.w_pde, 6);
  EXPECT_EQ(ex.base.resolved["sweep"], j["sweep"]);  // the sweep as written
  // --set wins over a value's setting; the scale does too.
  io::Experiment set = io::load_experiment(path, {"train.adam_steps=7"});
  EXPECT_EQ(set.points[2].config.train.adam_steps, 7);
  EXPECT_EQ(set.points[2].config.train.collocation, 70);
  io::Experiment smoke = io::load_experiment(path, {"scale=smoke"});
  EXPECT_EQ(smoke.points[2].config.train.adam_steps, 30);
  EXPECT_EQ(smoke.points[2].config.train.collocation, 70);
  // Pinning the swept key drops the axis and its values' settings.
  io::Experiment pinned = io::load_experiment(path, {"train.lr=0.003"});
  ASSERT_EQ(pinned.points.size(), 2u);
  EXPECT_EQ(pinned.points[0].config.train.adam_steps, 6000);

  auto fails = [&](const json& sweep) {
    j["sweep"] = sweep;
    auto bad = test::write_config(dir, "bad.json", j);
    return message_of([&] { io::load_experiment(bad); });
  };
  std::string msg = fails({{"train.lr", {1e-3, {{"value", 3e-3}, {"with", json::array()}}}}});
  EXPECT_EQ(msg.rfind("sweep.train.lr[1].with: expected a non-empty object", 0), 0u) << msg;
  msg = fails({{"train.lr", {{{"value", 3e-3}, {"with", {{"train.w_pde", 9}}}}}}, {"train.w_pde", {5}}});
  EXPECT_EQ(msg.rfind("sweep.train.lr[0].with.train.w_pde: sets the swept key train.w_pde", 0), 0u) << msg;
  msg = fails({{"train.lr", {{{"value", 3e-3}, {"with", {{"train.adam_steps", 9}}}}}},
               {"train.w_pde", {{{"value", 5}, {"with", {{"train.adam_steps", 8}}}}}}});
  EXPECT_EQ(msg.rfind("sweep.train.w_pde: the settings of two swept values conflict: train.adam_steps and "
                      "train.adam_steps (point train.lr=0.003,train.w_pde=5)", 0), 0u) << msg;
  msg = fails({{"train.lr", {{{"value", 3e-3}, {"with", {{"train.adam_steps", -4}}}}}}});
  EXPECT_EQ(msg.rfind("sweep point train.lr=0.003: ", 0), 0u) << msg;
  EXPECT_NE(msg.find("train.adam_steps"), std::string::npos) << msg;
}

TEST(Variants, ScalesApplyUnderExplicitSets) {
  auto dir = test::fresh_dir("variants_scale");
  json j = test::read_json(test::source_path("experiments/value_3d_code.json"));
  j["scales"] = {{"smoke", {{"train.collocation", 50}}}, {"medium", {{"train.adam_steps", 500}}}};
  auto path = test::write_config(dir, "c.json", j);
  auto full = io::load_config(path);
  EXPECT_EQ(full.train.adam_steps, 6000);
  auto smoke = io::load_config(path, {"scale=smoke"});
  EXPECT_EQ(smoke.train.adam_steps, 30);  // built-in smoke entry
  EXPECT_EQ(smoke.train.collocation, 50); // the config's own smoke entry
  EXPECT_EQ(smoke.simulate.paths, 16);
  EXPECT_EQ(smoke.resolved["scale"], "smoke");
  auto pinned = io::load_config(path, {"scale=smoke", "train.adam_steps=77"});
  EXPECT_EQ(pinned.train.adam_steps, 77);  // --set wins over the scale
  EXPECT_EQ(io::load_config(path, {"scale=medium"}).train.adam_steps, 500);
  std::string msg = message_of([&] { io::load_config(path, {"scale=huge"}); });
  EXPECT_EQ(msg.rfind("scale: unknown scale \"huge\" (this config has: full, smoke, medium)", 0), 0u) << msg;
}

TEST(Variants, BaseChainsMerge) {
  auto dir = test::fresh_dir("variants_base");
  std::filesystem::copy_file(test::source_path("experiments/value_3d_code.json"), dir / "parent.json");
  json child = {{"base", "parent.json"}, {"name", "child"}, {"train", {{"adam_steps", 123}}}};
  auto path = test::write_config(dir, "child.json", child);
  auto cfg = io::load_config(path);
  EXPECT_EQ(cfg.name, "child");
  EXPECT_EQ(cfg.train.adam_steps, 123);
  EXPECT_EQ(cfg.train.lbfgs_steps, 2000);  // inherited
  EXPECT_EQ(cfg.n(), 3);
  json loop = {{"base", "loop.json"}};
  auto lp = test::write_config(dir, "loop.json", loop);
  EXPECT_NE(message_of([&] { io::load_config(lp); }).find("more than 8 levels"), std::string::npos);
  json missing = {{"base", "nope.json"}};
  auto mp = test::write_config(dir, "missing.json", missing);
  EXPECT_NE(message_of([&] { io::load_config(mp); }).find("base: no such file"), std::string::npos);
}

}  // namespace
}  // namespace pirl
