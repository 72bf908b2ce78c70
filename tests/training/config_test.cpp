// The train section is validated where it enters: bad values exit with 2
// and a message naming the JSON path and the rule.
#include <gtest/gtest.h>

#include "core/error.hpp"
#include "io/config.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

const char* kConfig = "experiments/value_3d_code.json";

void expect_input_error(const std::string& set, const std::string& path_in_message) {
  auto r = test::run_pirl({"train", test::source_path(kConfig), "--set", set, "--out",
                           test::fresh_dir("run").string(), "-q"});
  EXPECT_EQ(r.exit_code, 2) << set << "\n" << r.err;
  EXPECT_NE(r.err.find(path_in_message), std::string::npos) << r.err;
}

TEST(TrainConfig, LayerWidthZeroExits2) { expect_input_error("train.hidden=[32,0,32]", "train.hidden[1]"); }
TEST(TrainConfig, UnknownActivationExits2) { expect_input_error("train.activation=relu", "train.activation"); }
TEST(TrainConfig, TestSliceOutsideDomainExits2) { expect_input_error("evaluate.test_t=[2.5]", "evaluate.test_t[0]"); }
TEST(TrainConfig, InteriorIntervalOutsideDomainExits2) {
  expect_input_error("train.interior_t=[1.0,3.0]", "train.interior_t");
}
TEST(TrainConfig, OutputTransformMustFitTheProblem) {
  expect_input_error("train.output=safety_linear", "train.output");
}

TEST(TrainConfig, DefaultsAreResolved) {
  auto cfg = io::load_config(test::source_path(kConfig));
  EXPECT_EQ(cfg.train.protocol, training::Protocol::well_posed);
  ASSERT_EQ(cfg.train.interior_t.size(), 2u);
  EXPECT_DOUBLE_EQ(cfg.train.interior_t[0], 1.0);
  EXPECT_DOUBLE_EQ(cfg.train.interior_t[1], 1.5);
  EXPECT_TRUE(cfg.resolved["train"].contains("lbfgs_steps"));
  EXPECT_THROW(io::load_config(test::source_path(kConfig), {"train.collocation=-1"}), InputError);
}

}  // namespace
}  // namespace pirl
