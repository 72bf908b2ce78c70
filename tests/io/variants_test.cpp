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
