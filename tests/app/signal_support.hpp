// Configs and checks shared by the signal tests (SIGINT / SIGTERM, default
// suite) and the SIGKILL soak test (slow).
#pragma once
#include <chrono>
#include <filesystem>
#include <string>
#include <thread>

#include <gtest/gtest.h>
#include <torch/script.h>

#include "support/test_support.hpp"

namespace pirl::test::signals {

// A small value-3d training run on exact data: `adam` Adam steps and `lbfgs`
// L-BFGS iterations, checkpoints every `every` steps.
inline nlohmann::json train_config(int adam, int lbfgs, int every) {
  auto j = read_json(source_path("tests/data/configs/train_ok.json"));
  j["train"] = {{"hidden", {16, 16}}, {"collocation", 100}, {"adam_steps", adam},   {"lbfgs_steps", lbfgs},
                {"lbfgs_chunk", 10},  {"checkpoint_every", every}, {"log_every", 50}, {"resample_every", 250}};
  return j;
}

// Polls until `p` exists or `timeout_s` passes.
inline bool wait_for(const std::filesystem::path& p, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (std::filesystem::exists(p)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// The exported models' parameters are bit-identical.
inline void expect_same_model(const std::filesystem::path& a, const std::filesystem::path& b) {
  auto ma = torch::jit::load(a.string()), mb = torch::jit::load(b.string());
  auto pa = ma.named_parameters(), pb = mb.named_parameters();
  ASSERT_EQ(pa.size(), pb.size());
  auto ib = pb.begin();
  size_t n = 0;
  for (auto ia = pa.begin(); ia != pa.end(); ++ia, ++ib, ++n) {
    EXPECT_EQ((*ia).name, (*ib).name);
    EXPECT_TRUE(torch::equal((*ia).value, (*ib).value)) << (*ia).name << " differs";
  }
  EXPECT_GT(n, 0u);
}

}  // namespace pirl::test::signals
