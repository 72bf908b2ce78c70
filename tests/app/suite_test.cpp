// The experiment suite end to end at smoke scale: every experiment of
// experiments/suite.json runs, and the outputs are well-formed with finite
// errors. (The accuracy targets live in the full-scale suite, not here.)
// Also `pirl run` on a sweep config, and fast failure on a bad suite.
#include <algorithm>
#include <cmath>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "support/test_support.hpp"

namespace pirl {
namespace {

bool finite_number(const nlohmann::json& v) { return v.is_number() && std::isfinite(v.get<double>()); }

TEST(CliSuite, SmokeScaleRunsEveryExperiment) {
  auto dir = test::fresh_dir("suite_smoke");
  auto r = test::run_pirl({"suite", test::source_path("experiments/suite.json"), "--set", "scale=smoke", "--out",
                           dir.string(), "--threads", "2", "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err.substr(r.err.size() > 4000 ? r.err.size() - 4000 : 0);
  auto suite = test::read_json(test::source_path("experiments/suite.json"));
  auto m = test::read_json(dir / "metrics.json");
  EXPECT_EQ(m["scale"], "smoke");
  ASSERT_EQ(m["experiments"].size(), suite["experiments"].size());
  for (size_t i = 0; i < m["experiments"].size(); ++i) {
    const auto& e = m["experiments"][i];
    SCOPED_TRACE(e["id"].get<std::string>());
    EXPECT_TRUE(e["ok"].get<bool>()) << e["error"];
    // A seeded experiment has one run per seed, in seed_<s>/.
    const auto entry_dir = dir / e["id"].get<std::string>();
    std::vector<std::filesystem::path> runs_of_entry;
    for (const auto& seed : suite["experiments"][i].value("seeds", nlohmann::json::array()))
      runs_of_entry.push_back(entry_dir / ("seed_" + std::to_string(seed.get<int>())));
    if (runs_of_entry.empty()) runs_of_entry.push_back(entry_dir);
    EXPECT_EQ(e["seeds"], suite["experiments"][i].value("seeds", nlohmann::json::array()));
    std::vector<double> error_of_run;  // one seed-dependent error per run
    for (const auto& run : runs_of_entry) {
      auto em = test::read_json(run / "metrics.json");
      if (suite["experiments"][i].value("command", "run") == "features") {  // feature learning, one run or a sweep
        const auto runs = em.contains("points") ? em["points"] : nlohmann::json::array({em});
        EXPECT_GE(runs.size(), 1u);
        for (const auto& p : runs)
          for (const char* key : {"representation_err_pct", "reconstruction_err_pct", "assumption1_spread"})
            EXPECT_TRUE(finite_number(p[key])) << key;
        error_of_run.push_back(runs[0]["representation_err_pct"].get<double>());
      } else if (em.contains("points")) {  // a sweep
        EXPECT_GE(em["points"].size(), 2u);
        for (const auto& p : em["points"]) EXPECT_TRUE(finite_number(p["test"]["pct_err"]));
        EXPECT_TRUE(std::filesystem::exists(run / "sweep.csv"));
        error_of_run.push_back(em["points"][0]["test"]["pct_err"].get<double>());
      } else if (em.contains("pinn")) {  // sample complexity: three curves
        for (const char* c : {"full", "reduced", "pinn"}) {
          ASSERT_GE(em[c].size(), 2u) << c;
          for (const auto& row : em[c]) EXPECT_TRUE(finite_number(row["pct_err"])) << c;
        }
        error_of_run.push_back(em["reduced"][0]["pct_err"].get<double>());
      } else {
        EXPECT_TRUE(finite_number(em["test"]["abs_err"]));
        EXPECT_TRUE(finite_number(em["test"]["pct_err"]));
        EXPECT_TRUE(finite_number(em["mc"]["test"]["abs_err"]));
        error_of_run.push_back(em["test"]["pct_err"].get<double>());
      }
    }
    // Each seed is its own run: the seeds give other errors.
    if (error_of_run.size() > 1) {
      EXPECT_NE(error_of_run[0], error_of_run[1]);
    }
  }
  std::string report = test::read_text(dir / "REPORT.md");
  EXPECT_NE(report.find("--set scale=smoke` at commit "), std::string::npos);
  EXPECT_NE(report.find("| MC with reduction (10) | 73.9 |"), std::string::npos) << "paper's numbers beside ours";
  EXPECT_EQ(report.find("FAILED"), std::string::npos);
  EXPECT_EQ(report.find("| - | - |"), std::string::npos) << "a row with neither the paper's number nor ours";
  // A seeded experiment's rows: the median over its seeds and their range.
  const std::regex seeded(R"(\| PINN % error of phi at t = 0\.5 \| 5 \| ([0-9.e+-]+) \[([0-9.e+-]+), ([0-9.e+-]+)\] \|)");
  std::smatch m6;
  ASSERT_TRUE(std::regex_search(report, m6, seeded)) << report.substr(0, 3000);
  EXPECT_LE(std::stod(m6[2]), std::stod(m6[1]));
  EXPECT_LE(std::stod(m6[1]), std::stod(m6[3]));
  EXPECT_LT(std::stod(m6[2]), std::stod(m6[3])) << "three seeds, one number";
  EXPECT_NE(report.find("| quantity | paper | ours, median [range] of 3 seeds |"), std::string::npos);
}

TEST(CliSuite, SweepRunWritesOneRunPerPointAndAComparison) {
  auto dir = test::fresh_dir("sweep_run");
  auto r = test::run_pirl({"run", test::source_path("experiments/ablation_pde_points.json"), "--set", "scale=smoke",
                           "--out", dir.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "metrics.json");
  ASSERT_EQ(m["points"].size(), 2u);
  EXPECT_EQ(m["points"][0]["label"], "train.collocation=100");
  EXPECT_EQ(m["points"][1]["values"]["train.collocation"], 200);
  for (const auto& p : m["points"]) {
    auto pm = test::read_json(dir / p["dir"].get<std::string>() / "metrics.json");
    EXPECT_EQ(pm["test"]["pct_err"], p["test"]["pct_err"]);
    auto resolved = test::read_json(dir / p["dir"].get<std::string>() / "config.resolved.json");
    EXPECT_EQ(resolved["train"]["collocation"], p["values"]["train.collocation"]);
  }
  std::string csv = test::read_text(dir / "sweep.csv");
  EXPECT_EQ(csv.rfind("point,train.collocation,test_pct_err", 0), 0u) << csv;
  // Without evaluate.states the state columns are nan and the report has none.
  EXPECT_NE(csv.find(",states_pct_err,states_abs_err,train_s,wall_s\n"), std::string::npos) << csv;
  EXPECT_NE(csv.find(",nan,nan,"), std::string::npos) << csv;
  EXPECT_TRUE(m["points"][0]["states"].is_null());
  EXPECT_EQ(test::read_text(dir / "report.md").find("at states"), std::string::npos);
}

// With evaluate.states each point's end-to-end error at states of the full
// system is the sweep's too: in sweep.csv, metrics.json and report.md, equal
// to the point's own metrics.json (state_eval.all).
TEST(CliSuite, SweepRunReportsEachPointsErrorAtStates) {
  auto dir = test::fresh_dir("sweep_states");
  auto r = test::run_pirl({"run", test::source_path("experiments/ablation_pde_points.json"), "--set", "scale=smoke",
                           "--set", "evaluate.states={\"count\": 64, \"lower\": -0.5, \"upper\": 0.5}", "--out",
                           dir.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = test::read_json(dir / "metrics.json");
  ASSERT_EQ(m["points"].size(), 2u);
  auto cells_of = [](const std::string& line) {
    std::vector<std::string> cells;
    std::istringstream in(line);
    for (std::string c; std::getline(in, c, ',');) cells.push_back(c);
    return cells;
  };
  std::istringstream csv(test::read_text(dir / "sweep.csv"));
  std::string line;
  std::getline(csv, line);
  const std::vector<std::string> cols = cells_of(line);
  const auto col = std::find(cols.begin(), cols.end(), "states_pct_err") - cols.begin();
  ASSERT_LT(size_t(col), cols.size()) << line;
  for (const auto& p : m["points"]) {
    auto pm = test::read_json(dir / p["dir"].get<std::string>() / "metrics.json");
    ASSERT_TRUE(pm.contains("state_eval"));
    EXPECT_EQ(p["states"], pm["state_eval"]["all"]);
    EXPECT_GT(p["states"]["points"].get<int64_t>(), 0);
    std::getline(csv, line);
    const std::vector<std::string> cells = cells_of(line);
    ASSERT_EQ(cells.size(), cols.size()) << line;
    const double pct = pm["state_eval"]["all"]["pct_err"].get<double>();
    EXPECT_NEAR(std::stod(cells[size_t(col)]), pct, 1e-7 * pct) << line;
  }
  EXPECT_NE(test::read_text(dir / "report.md").find("| % error at states |"), std::string::npos);
}

TEST(CliSuite, BadSuiteFailsBeforeRunningAnything) {
  auto dir = test::fresh_dir("suite_bad");
  auto suite = test::read_json(test::source_path("experiments/suite.json"));
  suite["experiments"][3]["set"] = {{"train.adam_steps", -1}};
  // The suite's configs are relative to it: copy them beside the bad suite.
  for (const auto& f : std::filesystem::directory_iterator(test::source_path("experiments")))
    if (f.path().extension() == ".json") std::filesystem::copy_file(f.path(), dir / f.path().filename());
  auto path = test::write_config(dir, "suite.json", suite);
  auto r = test::run_pirl({"suite", path, "--out", (dir / "out").string(), "-q"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("suite experiment " + suite["experiments"][3]["id"].get<std::string>()), std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("train.adam_steps"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
}

// "seeds" must be a non-empty list of distinct integers >= 1: exit 2, the
// JSON path named, nothing written.
TEST(CliSuite, BadSeedsAreLocatedInputErrors) {
  auto dir = test::fresh_dir("suite_bad_seeds");
  for (const auto& f : std::filesystem::directory_iterator(test::source_path("experiments")))
    if (f.path().extension() == ".json") std::filesystem::copy_file(f.path(), dir / f.path().filename());
  const std::vector<std::pair<nlohmann::json, std::string>> cases = {
      {nlohmann::json::array(), "experiments[2].seeds: expected a non-empty array of seeds, got []"},
      {{1, 0}, "experiments[2].seeds: seeds must be integers >= 1, got 0"},
      {{1, -2}, "experiments[2].seeds: seeds must be integers >= 1, got -2"},
      {{2, 2}, "experiments[2].seeds: duplicate seed 2"}};
  for (const auto& [seeds, message] : cases) {
    auto suite = test::read_json(test::source_path("experiments/suite.json"));
    suite["experiments"][2]["seeds"] = seeds;
    auto path = test::write_config(dir, "suite.json", suite);
    auto r = test::run_pirl({"suite", path, "--out", (dir / "out").string(), "-q"});
    EXPECT_EQ(r.exit_code, 2) << seeds;
    EXPECT_NE(r.err.find(message), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  }
}

}  // namespace
}  // namespace pirl
