// The dataset diagnostics end to end: `pirl train --data FILE` with foreign
// data warns of each check it fails, records them in metrics.json, and under
// train.strict_data refuses the file (exit 2) before the run directory
// exists; `pirl run` on its own data reports no findings.
#include <cmath>
#include <set>

#include <gtest/gtest.h>

#include "io/dataset_csv.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

nlohmann::json base() { return test::read_json(test::source_path("tests/data/configs/train_ok.json")); }

test::CliResult pirl(const std::vector<std::string>& args) { return test::run_pirl_in_process(args); }

TEST(DataChecksCli, ForeignDataWarnAndStrictDataRefuses) {
  auto dir = test::fresh_dir("data_checks_cli");
  const auto cfg = test::write_config(dir, "c.json", base());  // costs 0.05 ξ², T = 1.5
  auto r = pirl({"simulate", cfg, "--out", (dir / "sim").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto d = io::read_dataset_csv(dir / "sim" / "dataset.csv");

  // The data of another tool: zero standard errors, a φ above 1, terminal
  // rows of another cost, and no t = 0 slice.
  std::vector<sampling::DataRow> rows;
  bool bumped = false;
  for (auto r2 : d.rows) {
    if (r2.t == 0.0) continue;
    if (std::abs(r2.horizon) < 1e-12) {
      double g = 0;
      for (double x : r2.xi) g += 0.2 * x * x;
      r2.value = std::exp(-g);
    } else {
      r2.stderr_value = 0.0;
      if (!bumped) r2.value = 1.5, bumped = true;
    }
    r2.log_value = std::log(r2.value);
    rows.push_back(r2);
  }
  d.rows = rows;
  d.meta["quantity"] = "phi";
  const auto foreign = dir / "foreign.csv";
  io::write_dataset_csv(foreign, d);

  r = pirl({"train", cfg, "--data", foreign.string(), "--out", (dir / "t").string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* check : {"terminal", "range", "stderr", "coverage"})
    EXPECT_NE(r.err.find(std::string("train: warning: data check ") + check + ": "), std::string::npos)
        << check << "\n" << r.err;
  EXPECT_NE(r.err.find("no row at t = 0 (1 of 16 grid times)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("foreign.csv:"), std::string::npos) << r.err;  // rows are located
  const auto m = test::read_json(dir / "t" / "metrics.json");
  ASSERT_TRUE(m.contains("data_checks")) << m.dump(2);
  EXPECT_FALSE(m["data_checks"]["ok"].get<bool>());
  std::set<std::string> found;
  for (const auto& f : m["data_checks"]["findings"]) found.insert(f["check"].get<std::string>());
  EXPECT_EQ(found, (std::set<std::string>{"terminal", "range", "stderr", "coverage"}));
  EXPECT_EQ(m["data_checks"]["coverage"]["times_with_rows"], 15);

  // Strict: an input error naming the file, and no run directory.
  r = pirl({"train", cfg, "--data", foreign.string(), "--out", (dir / "s").string(), "--set", "train.strict_data=true",
            "-q"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("train.strict_data: " + foreign.string() + " fails 4 data checks:"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "s"));

  // The pipeline's own data passes, and the report says so.
  r = pirl({"run", cfg, "--out", (dir / "run").string(), "--set", "train.strict_data=true", "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("data check"), std::string::npos) << r.err;
  const auto rm = test::read_json(dir / "run" / "metrics.json");
  EXPECT_TRUE(rm["data_checks"]["ok"].get<bool>()) << rm["data_checks"].dump(2);
  EXPECT_EQ(rm["data_checks"]["coverage"]["covered"], rm["data_checks"]["coverage"]["grid_points"]);
  EXPECT_NE(test::read_text(dir / "run" / "report.md").find("Data checks (terminal, range, stderr, coverage): no findings."),
            std::string::npos);
}

}  // namespace
}  // namespace pirl
