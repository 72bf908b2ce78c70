// The bad-input corpus through the CLI's code path (app::run_cli, in this
// process: each of the ~150 cases would otherwise pay ~1 s of LibTorch
// start-up), plus a sample of cases through the pirl binary itself. The
// slow label runs every case through the binary (bad_input_slow_test.cpp).
#include <gtest/gtest.h>

#include "app/bad_input_corpus.hpp"

namespace pirl {
namespace {

namespace corpus = test::corpus;

void run_in_process(const std::vector<corpus::Case>& cases, size_t min_cases) {
  ASSERT_GE(cases.size(), min_cases);
  size_t passed = 0;
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    passed += corpus::check_case(c, test::run_pirl_in_process(c.args)) ? 1 : 0;
  }
  EXPECT_EQ(passed, cases.size()) << passed << " of " << cases.size() << " cases pass";
}

// One test for the whole corpus in-process (each ctest process pays ~1.7 s
// of LibTorch start-up): every file is used by a case, the bases are valid,
// and every case passes.
TEST(BadInputCorpus, EveryCaseInProcess) {
  auto scratch = test::fresh_dir("scratch");
  const auto configs = corpus::config_cases(scratch / "c"), datasets = corpus::dataset_cases(scratch / "d"),
             models = corpus::model_cases(scratch / "m");
  corpus::expect_manifest_covers("bad_configs", configs);
  corpus::expect_manifest_covers("bad_datasets", datasets);
  corpus::expect_manifest_covers("bad_models", models);
  // The configs' common bases are valid: each bad config differs from a
  // working one by its defect only.
  for (const char* base : {"tests/data/configs/train_ok.json", "tests/data/bad_datasets/base.json"}) {
    auto out = test::fresh_dir("base");
    auto r = test::run_pirl_in_process({"reduce", test::source_path(base), "--out", out.string(), "-q"});
    EXPECT_EQ(r.exit_code, 0) << base << "\n" << r.err;
  }
  {
    SCOPED_TRACE("bad_configs");
    run_in_process(configs, 40);
  }
  {
    SCOPED_TRACE("bad_datasets");
    run_in_process(datasets, 20);
  }
  {
    SCOPED_TRACE("bad_models");
    run_in_process(models, 10);
  }
}

// The binary maps errors to exit codes and prints them exactly as run_cli
// does in-process: a few cases (syntax, semantics, a dataset, a model) through the real executable.
TEST(BadInputCorpus, SampleThroughTheBinary) {
  auto scratch = test::fresh_dir("scratch");
  std::vector<corpus::Case> all = corpus::config_cases(scratch), d = corpus::dataset_cases(scratch),
                            m = corpus::model_cases(scratch);
  all.insert(all.end(), d.begin(), d.end());
  all.insert(all.end(), m.begin(), m.end());
  const std::vector<std::string> picks = {"bad_configs/syntax_truncated.json", "bad_configs/combo_dt_sim_exceeds_dt.json",
                                          "bad_datasets/unsorted_time.csv", "bad_models/truncated model"};
  size_t ran = 0;
  for (const auto& c : all) {
    if (std::find(picks.begin(), picks.end(), c.name) == picks.end()) continue;
    SCOPED_TRACE(c.name);
    corpus::check_case(c, test::run_pirl(c.args));
    ++ran;
  }
  EXPECT_EQ(ran, picks.size());
}

}  // namespace
}  // namespace pirl
