// The run's device (core/device.hpp): the config key and the --device flag,
// their precedence, the refusal of devices this build lacks for every command
// that creates tensors, and the CPU-only fused jet stepping aside off the CPU.
#include <gtest/gtest.h>

#include <filesystem>
#include <sstream>

#include <torch/torch.h>

#include "core/device.hpp"
#include "io/device_spelling.hpp"
#include "core/error.hpp"
#include "models/jet.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

namespace fs = std::filesystem;

nlohmann::json tiny_config() {
  auto j = test::read_json(test::source_path("tests/data/configs/train_ok.json"));
  return j;
}

bool has(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

TEST(Device, SpellingsAndValidation) {
  for (std::string d : {"cpu", "cuda", "cuda:0", "cuda:12"}) EXPECT_TRUE(io::is_device_spelling(d)) << d;
  for (std::string d : {"", "gpu", "CPU", "cuda:", "cuda:-1", "cuda:x", "cuda:1234567890", "cuda0"})
    EXPECT_FALSE(io::is_device_spelling(d)) << d;
  EXPECT_NO_THROW(io::validate_device("cpu", "device"));
  try {
    io::validate_device("gpu", "device");
    FAIL() << "gpu accepted";
  } catch (const InputError& e) {
    EXPECT_TRUE(has(e.what(), "device: expected \"cpu\", \"cuda\" or \"cuda:<index>\", got \"gpu\"")) << e.what();
  }
  if (torch::cuda::is_available()) GTEST_SKIP() << "this LibTorch build has CUDA";
  try {
    io::validate_device("cuda:1", "device");
    FAIL() << "cuda accepted on a CPU-only build";
  } catch (const InputError& e) {
    EXPECT_TRUE(has(e.what(), "device: \"cuda:1\": this LibTorch build (or machine) has no CUDA device")) << e.what();
  }
}

TEST(Device, RunOptionsComeFromTheContext) {
  RunContext ctx;
  EXPECT_EQ(run_device(ctx), c10::Device(c10::kCPU));
  auto o = run_options(ctx, at::kFloat);
  EXPECT_EQ(o.dtype(), at::kFloat);
  EXPECT_TRUE(o.device().is_cpu());
  ctx.device = "cuda:1";  // the spelling is enough to build the options; nothing is allocated
  EXPECT_EQ(run_device(ctx), c10::Device(c10::kCUDA, 1));
  EXPECT_EQ(run_options(ctx, at::kDouble).device(), c10::Device(c10::kCUDA, 1));
}

TEST(Device, HostBridgesRoundTrip) {
  Eigen::MatrixXd m(2, 3);
  m << 1, 2, 3, 4, 5, 6;
  auto t = matrix_to_tensor(m, c10::TensorOptions().dtype(at::kFloat));
  ASSERT_EQ(t.sizes(), (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(t.scalar_type(), at::kFloat);
  EXPECT_EQ(t[1][0].item<double>(), 4.0);  // row-major, the same entries
  EXPECT_EQ(tensor_to_matrix(t), m);
}

// The fused jet is a CPU kernel: off the CPU "auto" falls back to autograd
// with a notice and "jet" is an input error, before any tensor is made.
TEST(Device, FusedJetStepsAsideOffTheCpu) {
  models::PinnOptions po;
  po.inputs = 3;
  po.hidden = {16, 16};
  const c10::Device cuda(c10::kCUDA, 0);
  std::ostringstream log;
  EXPECT_EQ(models::resolve_derivatives(po, 2, models::Derivatives::automatic, &log, cuda), models::DerivativePath::autograd);
  EXPECT_TRUE(has(log.str(), "the fused jet runs on the CPU only, the device is cuda:0")) << log.str();
  EXPECT_THROW(models::resolve_derivatives(po, 2, models::Derivatives::jet, nullptr, cuda), InputError);
  EXPECT_EQ(models::resolve_derivatives(po, 2, models::Derivatives::autograd, nullptr, cuda), models::DerivativePath::autograd);
}

TEST(Device, FlagIsCheckedForEveryTensorCommand) {
  auto dir = test::fresh_dir("device_flag");
  auto cfg = test::write_config(dir, "c.json", tiny_config());
  auto bad = test::run_pirl_in_process({"reduce", cfg, "--device", "tpu", "--out", (dir / "t").string()});
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_TRUE(has(bad.err, "--device: expected \"cpu\", \"cuda\" or \"cuda:<index>\", got \"tpu\"")) << bad.err;
  EXPECT_FALSE(fs::exists(dir / "t"));
  if (torch::cuda::is_available()) GTEST_SKIP() << "this LibTorch build has CUDA";
  const std::string bench = test::source_path("experiments/benchmarks/pinn_step.json");
  const std::vector<std::vector<std::string>> commands = {
      {"reduce", cfg},  {"simulate", cfg}, {"train", cfg, "--data", "exact"}, {"run", cfg},
      {"control", cfg}, {"features", cfg}, {"bench", bench}, {"predict", "model.pt", "--points", "p.csv"}};
  for (auto args : commands) {
    const fs::path out = dir / ("o_" + args[0]);
    args.insert(args.end(), {"--device", "cuda", "--out", out.string()});
    auto r = test::run_pirl_in_process(args);
    EXPECT_EQ(r.exit_code, 2) << args[0] << ": " << r.err;
    EXPECT_TRUE(has(r.err, "--device: \"cuda\": this LibTorch build (or machine) has no CUDA device")) << r.err;
    EXPECT_FALSE(fs::exists(out)) << args[0] << " wrote its run directory";
  }
}

// "device" in the config is honoured, located in errors, and --device wins.
TEST(Device, ConfigKeyAndPrecedence) {
  auto dir = test::fresh_dir("device_config");
  auto j = tiny_config();
  j["device"] = "cpu";
  auto ok = test::run_pirl_in_process({"reduce", test::write_config(dir, "cpu.json", j), "--out", (dir / "cpu").string()});
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_EQ(test::read_json(dir / "cpu" / "config.resolved.json").value("device", ""), "cpu");
  // The default is recorded too.
  auto def = test::run_pirl_in_process(
      {"reduce", test::write_config(dir, "def.json", tiny_config()), "--out", (dir / "def").string()});
  ASSERT_EQ(def.exit_code, 0) << def.err;
  EXPECT_EQ(test::read_json(dir / "def" / "config.resolved.json").value("device", ""), "cpu");

  j["device"] = "gpu";
  auto bad = test::run_pirl_in_process({"reduce", test::write_config(dir, "gpu.json", j), "--out", (dir / "gpu").string()});
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_TRUE(has(bad.err, "device: expected \"cpu\", \"cuda\" or \"cuda:<index>\", got \"gpu\"")) << bad.err;
  if (torch::cuda::is_available()) GTEST_SKIP() << "this LibTorch build has CUDA";
  j["device"] = "cuda";
  const auto cuda_cfg = test::write_config(dir, "cuda.json", j);
  for (std::string cmd : {"reduce", "run", "control", "features", "simulate"}) {
    auto r = test::run_pirl_in_process({cmd, cuda_cfg, "--out", (dir / ("cuda_" + cmd)).string()});
    EXPECT_EQ(r.exit_code, 2) << cmd << ": " << r.err;
    EXPECT_TRUE(has(r.err, "device: \"cuda\": this LibTorch build (or machine) has no CUDA device")) << r.err;
    EXPECT_FALSE(fs::exists(dir / ("cuda_" + cmd))) << cmd;
  }
  // The flag overrides the config.
  auto over = test::run_pirl_in_process({"reduce", cuda_cfg, "--device", "cpu", "--out", (dir / "over").string()});
  EXPECT_EQ(over.exit_code, 0) << over.err;
  EXPECT_EQ(test::read_json(dir / "over" / "config.resolved.json").value("device", ""), "cpu");  // what ran
  // The bench config has the same key.
  auto b = test::read_json(test::source_path("experiments/benchmarks/pinn_step.json"));
  b["device"] = "cuda";
  auto rb = test::run_pirl_in_process({"bench", test::write_config(dir, "bench.json", b), "--out", (dir / "b").string()});
  EXPECT_EQ(rb.exit_code, 2) << rb.err;
  EXPECT_TRUE(has(rb.err, "device: \"cuda\": this LibTorch build")) << rb.err;
}

}  // namespace
}  // namespace pirl
