// Config validation: every class of error names the JSON path, the value and
// the rule, and valid configs resolve with their defaults filled in.
#include <gtest/gtest.h>

#include "core/error.hpp"
#include "io/config.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

using nlohmann::json;

json base_3d() { return test::read_json(test::source_path("experiments/value_3d.json")); }

// Parses `j` and returns the InputError message ("" if it parsed).
std::string error_of(const json& j) {
  try {
    io::parse_config(j, "test");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Config, ExperimentsValidate) {
  for (const char* f : {"value_3d", "value_3d_code", "value_1000d", "value_1000d_code", "safety_3d"}) {
    SCOPED_TRACE(f);
    auto cfg = io::load_config(test::source_path(std::string("experiments/") + f + ".json"));
    EXPECT_EQ(cfg.k(), 2);
    EXPECT_EQ(cfg.grid.xi[0].size(), cfg.problem.kind == reduction::ProblemKind::value ? 10u : 11u);
    EXPECT_TRUE(cfg.resolved.contains("reduction"));
    EXPECT_TRUE(cfg.resolved["reduction"].contains("tolerance"));  // defaults filled in
  }
}

TEST(Config, UnknownKeysAreRejectedAtEveryLevel) {
  json j = base_3d();
  j["colour"] = "blue";
  EXPECT_EQ(error_of(j).rfind("colour: unknown key", 0), 0u) << error_of(j);
  j = base_3d();
  j["system"]["drift"]["A"]["dens"] = 1;
  EXPECT_NE(error_of(j).find("system.drift.A"), std::string::npos) << error_of(j);
  j = base_3d();
  j["grid"]["t"]["stp"] = 0.1;
  EXPECT_EQ(error_of(j).rfind("grid.t.stp: unknown key", 0), 0u) << error_of(j);
  j = base_3d();
  j["reduction"] = {{"tolerence", 1e-6}};
  EXPECT_EQ(error_of(j).rfind("reduction.tolerence: unknown key", 0), 0u) << error_of(j);
}

TEST(Config, WrongShapesNameTheShape) {
  json j = base_3d();
  j["system"]["drift"]["A"]["dense"] = {{1, 0}, {0, 1}, {0, 0}};
  EXPECT_EQ(error_of(j), "system.drift.A.dense: expected 3x3, got 3x2");
  j = base_3d();
  j["features"]["W"] = {{1, 1}, {0, 1}};
  EXPECT_EQ(error_of(j), "features.W: expected 3 columns (system.dim), got 2x2");
  j = base_3d();
  j["cost"]["weights"] = {0.5};
  EXPECT_EQ(error_of(j), "cost.weights: expected 2 entries, got 1");
  j = base_3d();
  j["grid"]["xi"].erase(1);
  EXPECT_EQ(error_of(j), "grid.xi: expected 2 axes (one per feature), got 1");
  j = base_3d();
  j["system"]["sigma"] = {{"diagonal", {1, 1}}};
  EXPECT_EQ(error_of(j), "system.sigma.diagonal: expected 3 entries, got 2");
}

TEST(Config, TypeErrorsAndNonFiniteNumbers) {
  json j = base_3d();
  j["problem"]["T"] = "long";
  EXPECT_EQ(error_of(j), "problem.T: expected a number, got a string \"long\"");
  j = base_3d();
  j["system"]["dim"] = 2.5;
  EXPECT_EQ(error_of(j), "system.dim: expected an integer in [1, 10000000], got a number 2.5");
  auto dir = test::fresh_dir("overflow");
  std::ofstream(dir / "inf.json") << R"({"problem": {"type": "value", "T": 1e999}})";
  try {
    io::load_config((dir / "inf.json").string());
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("number overflow parsing '1e999'"), std::string::npos) << e.what();
  }
  j = base_3d();
  j["problem"]["type"] = "valu";
  EXPECT_EQ(error_of(j), "problem.type: unknown value \"valu\" (expected one of \"value\", \"safety\")");
}

TEST(Config, StepSizesAndRanges) {
  json j = base_3d();
  j["grid"]["t"]["step"] = -0.1;
  EXPECT_EQ(error_of(j), "grid.t.step: expected a positive number, got -0.1");
  j = base_3d();
  j["problem"]["T"] = 0;
  EXPECT_EQ(error_of(j), "problem.T: expected a positive number, got 0");
  j = base_3d();
  j["grid"]["t"]["max"] = 2.0;
  EXPECT_NE(error_of(j).find("grid.t: times must lie in [0, problem.T = 1.5]"), std::string::npos);
  j = base_3d();
  j["evaluate"]["test_t"] = {2.5};
  EXPECT_EQ(error_of(j), "evaluate.test_t[0]: test slice t = 2.5 is outside the domain [0, 1.5]");
  j = base_3d();
  j["simulate"] = {{"dt_sim", 0.2}};
  EXPECT_EQ(error_of(j), "simulate.dt_sim: dt_sim = 0.2 exceeds the data grid's dt = 0.1");
}

TEST(Config, InconsistentCombinations) {
  json j = test::read_json(test::source_path("experiments/safety_3d.json"));
  j["cost"] = {{"type", "quadratic"}, {"weights", {1, 1}}};
  EXPECT_EQ(error_of(j), "cost.type: a safety problem needs a barrier: use \"min_affine\"");
  j = base_3d();
  j["features"] = {{"type", "sum"}, {"ranges", {{0, 1}, {1, 2}}}};
  EXPECT_EQ(error_of(j), "features.ranges[1]: ranges overlap at index 1");
  j = base_3d();
  j["features"] = {{"type", "squared_norm"}, {"ranges", {{0, 2}}}};
  j["cost"]["weights"] = {1.0};
  j["grid"]["xi"] = {{{"min", -1.0}, {"max", 1.0}, {"step", 0.5}}};
  EXPECT_NE(error_of(j).find("outside the feature's range"), std::string::npos) << error_of(j);
}

TEST(Config, OverridesAddressTheTree) {
  auto cfg = io::load_config(test::source_path("experiments/value_3d.json"),
                             {"cost.weights=[0.05,0.05]", "name=renamed", "grid.xi.0.step=0.05"});
  EXPECT_DOUBLE_EQ(cfg.cost.weights[0], 0.05);
  EXPECT_EQ(cfg.name, "renamed");
  EXPECT_EQ(cfg.grid.xi[0].size(), 19u);
  EXPECT_THROW(io::load_config(test::source_path("experiments/value_3d.json"), {"grid.xi.7.step=1"}), InputError);
  EXPECT_THROW(io::load_config(test::source_path("experiments/value_3d.json"), {"novalue"}), InputError);
}

TEST(Config, SyntaxErrorsNameLineAndColumn) {
  auto dir = test::fresh_dir("syntax");
  std::ofstream(dir / "bad.json") << "{\n  \"name\": \"x\",\n  \"problem\": {\"type\": }\n}\n";
  try {
    io::load_config((dir / "bad.json").string());
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.json:3:"), std::string::npos) << e.what();
  }
  std::ofstream(dir / "empty.json") << "  \n";
  EXPECT_THROW(io::load_config((dir / "empty.json").string()), InputError);
  std::ofstream(dir / "array.json") << "[1, 2]";
  EXPECT_THROW(io::load_config((dir / "array.json").string()), InputError);
}

}  // namespace
}  // namespace pirl
