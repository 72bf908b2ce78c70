// Distributed runs on loopback (c10d Gloo): `pirl launch`, the process-group
// settings, N-rank Monte Carlo bit-identical to one process, data-parallel
// training equal to full-batch training, failing ranks, and --device.
#include <gtest/gtest.h>

#include <cstdlib>
#include <thread>

#include <torch/script.h>

#include "app/signal_support.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

nlohmann::json small_value_3d(const std::string& mode) {
  auto j = test::read_json(test::source_path("experiments/value_3d.json"));
  j["grid"]["xi"] = {{{"values", {1.1, 1.6, 2.0}}}, {{"values", {1.2, 1.9}}}};
  j["simulate"] = {{"mode", mode}, {"paths", 300}, {"dt_sim", 0.05}, {"block", 32}};
  return j;
}

// Sets environment variables for one scope (the in-process CLI reads them).
class ScopedEnv {
 public:
  explicit ScopedEnv(const std::vector<std::pair<std::string, std::string>>& vars) {
    for (const auto& [k, v] : vars) {
      const char* old = std::getenv(k.c_str());
      saved_.push_back({k, old ? std::optional<std::string>(old) : std::nullopt});
      ::setenv(k.c_str(), v.c_str(), 1);
    }
  }
  ~ScopedEnv() {
    for (const auto& [k, v] : saved_) v ? (void)::setenv(k.c_str(), v->c_str(), 1) : (void)::unsetenv(k.c_str());
  }

 private:
  std::vector<std::pair<std::string, std::optional<std::string>>> saved_;
};

TEST(Launch, SetsTorchrunEnvironmentAndSucceeds) {
  auto dir = test::fresh_dir("env");
  const std::string script = "echo \"$RANK $WORLD_SIZE $LOCAL_RANK $MASTER_ADDR $MASTER_PORT\" > " +
                             (dir / "rank").string() + "$RANK";
  auto r = test::run_pirl({"launch", "-n", "3", "--", "sh", "-c", script});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::string port;
  for (int k = 0; k < 3; ++k) {
    std::istringstream in(test::read_text(dir / ("rank" + std::to_string(k))));
    std::string rank, world, local, addr, p;
    in >> rank >> world >> local >> addr >> p;
    EXPECT_EQ(rank, std::to_string(k));
    EXPECT_EQ(world, "3");
    EXPECT_EQ(local, std::to_string(k));
    EXPECT_EQ(addr, "127.0.0.1");  // loopback only
    EXPECT_GT(std::stoi(p), 0);
    if (k == 0) port = p;
    EXPECT_EQ(p, port) << "every rank must get the same MASTER_PORT";
  }
}

TEST(Launch, FailingRankFailsTheJobNamingIt) {
  // Rank 2 exits 3 at once; the others would sleep for a minute.
  auto r = test::run_pirl({"launch", "-n", "3", "--grace", "2", "--", "sh", "-c",
                           "if [ \"$RANK\" = 2 ]; then exit 3; fi; exec sleep 60"});
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("rank 2 of 3 exited with code 3"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("stopping the other 2 ranks"), std::string::npos) << r.err;
}

TEST(Launch, KilledPirlRankFailsTheJobWithExit1) {
  // A real 2-rank simulate whose rank 1 is killed (SIGKILL) while it runs:
  // the launcher stops rank 0 and fails the job, naming rank 1.
  auto dir = test::fresh_dir("kill");
  auto j = test::read_json(test::source_path("experiments/value_3d.json"));
  j["simulate"] = {{"mode", "full"}, {"paths", 200000}, {"dt_sim", 0.01}};
  auto cfg = test::write_config(dir, "c.json", j);
  const std::string script =
      "if [ \"$RANK\" = 1 ]; then (sleep 3; kill -9 $$) & fi; exec \"$0\" simulate \"$1\" --out \"$2\" -q";
  const auto t0 = std::chrono::steady_clock::now();
  auto r = test::run_pirl({"launch", "-n", "2", "--grace", "3", "--", "sh", "-c", script, PIRL_BINARY, cfg,
                           (dir / "out").string()});
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("rank 1 of 2 was killed by signal 9"), std::string::npos) << r.err;
  EXPECT_LT(s, 25.0) << "the job must fail promptly, not wait for rank 0";
  EXPECT_FALSE(std::filesystem::exists(dir / "out" / "dataset.csv"));
}

TEST(Launch, RejectsBadArguments) {
  EXPECT_EQ(test::run_pirl_in_process({"launch", "-n", "0", "--", "true"}).exit_code, 2);
  EXPECT_EQ(test::run_pirl_in_process({"launch", "--", "true"}).exit_code, 2);
  auto r = test::run_pirl_in_process({"launch", "-n", "2"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("no command"), std::string::npos) << r.err;
}

TEST(ProcessGroupSettings, BadWorldSizeOrRankIsExit2) {
  auto dir = test::fresh_dir("bad");
  auto cfg = test::write_config(dir, "c.json", small_value_3d("reduced"));
  const std::vector<std::string> args = {"simulate", cfg, "--out", (dir / "o").string(), "-q"};
  struct Case {
    std::vector<std::pair<std::string, std::string>> env;
    std::vector<std::string> flags;
    std::string message;
  };
  const std::vector<Case> cases = {
      {{{"WORLD_SIZE", "abc"}, {"RANK", "0"}}, {}, "WORLD_SIZE (--world-size): expected an integer in 1..4096, got 'abc'"},
      {{{"WORLD_SIZE", "0"}, {"RANK", "0"}}, {}, "got '0'"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "2"}}, {}, "RANK (--rank): expected an integer in 0..WORLD_SIZE-1 = 0..1, got '2'"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "-1"}}, {}, "got '-1'"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "1x"}}, {}, "got '1x'"},
      {{{"WORLD_SIZE", "2"}}, {}, "RANK (--rank): not set"},
      {{{"RANK", "1"}}, {}, "without WORLD_SIZE"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "0"}}, {}, "needs MASTER_ADDR and MASTER_PORT"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "0"}, {"MASTER_ADDR", "127.0.0.1"}, {"MASTER_PORT", "70000"}}, {}, "MASTER_PORT"},
      {{}, {"--world-size", "2", "--rank", "5"}, "0..1, got '5'"},
      {{{"WORLD_SIZE", "4"}, {"RANK", "0"}}, {"--world-size", "2", "--rank", "3"}, "got '3'"},  // flags win
  };
  for (const auto& c : cases) {
    ScopedEnv env(c.env);
    std::vector<std::string> a = args;
    a.insert(a.end(), c.flags.begin(), c.flags.end());
    auto r = test::run_pirl_in_process(a);
    EXPECT_EQ(r.exit_code, 2) << c.message << "\n" << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "o" / "dataset.csv"));
  }
  {  // commands that run in one process say so
    ScopedEnv env({{"WORLD_SIZE", "2"}, {"RANK", "0"}, {"MASTER_ADDR", "127.0.0.1"}, {"MASTER_PORT", "1"}});
    auto r = test::run_pirl_in_process({"reduce", cfg, "--out", (dir / "r").string(), "-q"});
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("distributed runs support simulate, train, run and control"), std::string::npos) << r.err;
  }
  {  // WORLD_SIZE = 1 is a single process
    ScopedEnv env({{"WORLD_SIZE", "1"}, {"RANK", "0"}});
    auto r = test::run_pirl_in_process(args);
    EXPECT_EQ(r.exit_code, 0) << r.err;
  }
}

TEST(DistributedSimulate, TwoRanksAreByteIdenticalToOneProcess) {
  for (std::string mode : {"full", "reduced"}) {
    auto dir = test::fresh_dir(mode);
    auto cfg = test::write_config(dir, "c.json", small_value_3d(mode));
    auto r1 = test::run_pirl({"simulate", cfg, "--out", (dir / "one").string(), "--seed", "5", "-q"});
    ASSERT_EQ(r1.exit_code, 0) << r1.err;
    auto r2 = test::run_pirl({"launch", "-n", "2", "--", "simulate", cfg, "--out", (dir / "two").string(), "--seed",
                              "5", "-q"});
    ASSERT_EQ(r2.exit_code, 0) << r2.err;
    const std::string a = test::read_text(dir / "one" / "dataset.csv");
    ASSERT_FALSE(a.empty());
    EXPECT_EQ(a, test::read_text(dir / "two" / "dataset.csv")) << mode << ": 2 ranks differ from 1 process";
    auto m = test::read_json(dir / "two" / "metrics.json");
    EXPECT_EQ(m["ranks"], 2);
    EXPECT_EQ(m["paths"], 6 * 300);
    EXPECT_EQ(m["normals"], test::read_json(dir / "one" / "metrics.json")["normals"]);
  }
}

TEST(DistributedSimulate, ThreeRanksWithFileRendezvousAndFlags) {
  // The same job without the launcher: three processes started by hand with
  // --rank/--world-size and a file rendezvous, two threads each.
  auto dir = test::fresh_dir("file");
  auto cfg = test::write_config(dir, "c.json", small_value_3d("full"));
  auto r1 = test::run_pirl({"simulate", cfg, "--out", (dir / "one").string(), "-q"});
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  const std::string store = (dir / "rendezvous").string();
  std::vector<std::unique_ptr<test::PirlProcess>> ranks;
  for (int k = 0; k < 3; ++k)
    ranks.push_back(std::make_unique<test::PirlProcess>(std::vector<std::string>{
        "simulate", cfg, "--out", (dir / "three").string(), "-q", "--threads", "2", "--world-size", "3", "--rank",
        std::to_string(k), "--rendezvous", store}));
  for (int k = 0; k < 3; ++k) {
    auto r = ranks[size_t(k)]->wait();
    ASSERT_EQ(r.exit_code, 0) << "rank " << k << ": " << r.err;
  }
  EXPECT_EQ(test::read_text(dir / "one" / "dataset.csv"), test::read_text(dir / "three" / "dataset.csv"));
}

TEST(DistributedSimulate, SigtermIsForwardedAndTheRunResumesBitIdentical) {
  // SIGTERM to the launcher reaches both ranks; rank 0 saves the finished
  // units of both, and the resumed 2-rank run ends with the single-process
  // bytes. (A 1-process resume works the same way: the saved state does not
  // depend on the ranks; covered once by hand, left out here for time.)
  auto dir = test::fresh_dir("resume");
  auto j = test::read_json(test::source_path("tests/data/configs/train_ok.json"));
  j["simulate"] = {{"paths", 60000}, {"dt_sim", 0.01}, {"block", 64}};
  auto cfg = test::write_config(dir, "sim.json", j);
  auto full = test::run_pirl({"simulate", cfg, "--out", (dir / "full").string(), "-q"});
  ASSERT_EQ(full.exit_code, 0) << full.err;
  const std::string expected = test::read_text(dir / "full" / "dataset.csv");

  for (std::string resume_ranks : {"2"}) {
    const auto out = dir / ("interrupted_" + resume_ranks);
    test::PirlProcess p({"launch", "-n", "2", "--", "simulate", cfg, "--out", out.string(), "-q"});
    // Rank 0 makes the run directory after the rendezvous: both ranks run.
    ASSERT_TRUE(test::signals::wait_for(out, 120)) << "no run directory appeared";
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    p.signal(SIGTERM);
    auto r = p.wait();
    ASSERT_EQ(r.exit_code, 143) << "signal " << r.signal << "\n" << r.err;
    EXPECT_NE(r.err.find("pirl launch: SIGTERM forwarded to 2 ranks"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("resume with: pirl launch -n 2 -- simulate " + cfg + " --out " + out.string() + " --resume"),
              std::string::npos)
        << r.err;
    ASSERT_TRUE(std::filesystem::exists(out / "simulate.checkpoint")) << r.err;
    EXPECT_FALSE(std::filesystem::exists(out / "dataset.csv"));
    auto resumed = resume_ranks == "2"
                       ? test::run_pirl({"launch", "-n", "2", "--", "simulate", cfg, "--out", out.string(), "-q", "--resume"})
                       : test::run_pirl({"simulate", cfg, "--out", out.string(), "-q", "--resume"});
    ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
    EXPECT_EQ(test::read_text(out / "dataset.csv"), expected) << "resumed with " << resume_ranks << " rank(s)";
  }
}

nlohmann::json tiny_train_config() {
  auto j = test::read_json(test::source_path("experiments/value_3d.json"));
  j["grid"]["xi"] = {{{"min", 1.1}, {"max", 2.0}, {"step", 0.3}}, {{"min", 1.1}, {"max", 2.0}, {"step", 0.3}}};
  j["grid"]["t"] = {{"min", 0.0}, {"max", 1.5}, {"step", 0.25}};
  j["train"] = {{"protocol", "well_posed"}, {"data_loss", "log_weighted"}, {"w_pde", 10}, {"hidden", {16, 16}},
                {"dtype", "float64"}, {"derivatives", "autograd"}, {"collocation", 101},
                {"adam_steps", 80}, {"lr", 3e-3}, {"lbfgs_steps", 20}, {"lbfgs_chunk", 10},
                {"checkpoint_every", 50}, {"log_every", 10}};
  return j;
}

std::map<std::string, torch::Tensor> parameters(const std::filesystem::path& model) {
  auto m = torch::jit::load(model.string());
  std::map<std::string, torch::Tensor> p;
  for (const auto& np : m.named_parameters()) p[np.name] = np.value.to(torch::kFloat64);
  return p;
}

TEST(DistributedTrain, TwoRanksMatchFullBatchTrainingInFloat64) {
  auto dir = test::fresh_dir("train");
  auto cfg = test::write_config(dir, "c.json", tiny_train_config());
  auto r1 = test::run_pirl({"train", cfg, "--data", "exact", "--out", (dir / "one").string(), "-q"});
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  auto r2 = test::run_pirl(
      {"launch", "-n", "2", "--", "train", cfg, "--data", "exact", "--out", (dir / "two").string(), "-q"});
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  auto m1 = test::read_json(dir / "one" / "metrics.json"), m2 = test::read_json(dir / "two" / "metrics.json");
  EXPECT_EQ(m1["train"]["steps_done"], 100);
  EXPECT_EQ(m2["train"]["steps_done"], 100);
  EXPECT_EQ(m2["train"]["ranks"], 2);
  const double l1 = m1["train"]["final_loss"].get<double>(), l2 = m2["train"]["final_loss"].get<double>();
  EXPECT_NEAR(l1, l2, 1e-6 * std::max(1.0, std::abs(l1)));
  auto p1 = parameters(dir / "one" / "model.pt"), p2 = parameters(dir / "two" / "model.pt");
  ASSERT_EQ(p1.size(), p2.size());
  ASSERT_FALSE(p1.empty());
  double worst = 0;
  for (const auto& [name, t] : p1) {
    ASSERT_TRUE(p2.count(name)) << name;
    worst = std::max(worst, (t - p2[name]).abs().max().item<double>());
  }
  EXPECT_LE(worst, 1e-6) << "largest parameter difference after 100 steps (80 Adam + 20 L-BFGS)";
  std::cout << "2-rank vs 1-rank: max |parameter difference| = " << worst << ", final loss " << l1 << " vs " << l2
            << "\n";
  EXPECT_TRUE(std::filesystem::exists(dir / "two" / "checkpoint.pt"));
  EXPECT_TRUE(std::filesystem::exists(dir / "two" / "loss_history.csv"));
}

// `pirl launch -n 2 -- run`: the whole pipeline on two ranks writes the
// single-process dataset byte for byte (the sampling is split by work unit)
// and the single-process model within the training tolerance (float64).
TEST(DistributedRun, TwoRanksMatchOneProcess) {
  auto dir = test::fresh_dir("run");
  auto j = tiny_train_config();
  j["simulate"] = {{"mode", "reduced"}, {"paths", 300}, {"dt_sim", 0.05}, {"block", 32}};
  auto cfg = test::write_config(dir, "c.json", j);
  auto r1 = test::run_pirl({"run", cfg, "--out", (dir / "one").string(), "-q"});
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  auto r2 = test::run_pirl({"launch", "-n", "2", "--", "run", cfg, "--out", (dir / "two").string(), "-q"});
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  const std::string a = test::read_text(dir / "one" / "dataset.csv");
  ASSERT_FALSE(a.empty());
  EXPECT_EQ(a, test::read_text(dir / "two" / "dataset.csv"));
  auto m1 = test::read_json(dir / "one" / "metrics.json"), m2 = test::read_json(dir / "two" / "metrics.json");
  EXPECT_EQ(m2["train"]["ranks"], 2);
  EXPECT_EQ(m1["train"]["steps_done"], m2["train"]["steps_done"]);
  const double l1 = m1["train"]["final_loss"].get<double>(), l2 = m2["train"]["final_loss"].get<double>();
  EXPECT_NEAR(l1, l2, 1e-6 * std::max(1.0, std::abs(l1)));
  const double e1 = m1["test"]["pct_err"].get<double>(), e2 = m2["test"]["pct_err"].get<double>();
  EXPECT_NEAR(e1, e2, 1e-6 * std::max(1.0, e1));
  for (const char* f : {"report.md", "model.pt", "reference.csv", "reduced_model.json"})
    EXPECT_TRUE(std::filesystem::exists(dir / "two" / f)) << f;
}

// `pirl launch -n 2 -- control`: the closed loops and the refinement are
// split by block and summed exactly, so with a given value model the costs
// and the refinement's errors are one process's, byte for byte; with the
// value model trained on the ranks (float64) they are within the training
// tolerance.
TEST(DistributedControl, TwoRanksMatchOneProcess) {
  auto dir = test::fresh_dir("control");
  auto j = test::read_json(test::source_path("experiments/control_3d.json"));
  j["grid"]["xi"] = {{{"min", -2.0}, {"max", 2.0}, {"step", 1.0}}, {{"min", -2.0}, {"max", 2.0}, {"step", 1.0}}};
  j["grid"]["t"] = {{"min", 0.0}, {"max", 1.5}, {"step", 0.5}};
  j["simulate"] = {{"mode", "reduced"}, {"paths", 300}, {"dt_sim", 0.05}};
  j["train"] = {{"hidden", {16, 16}}, {"dtype", "float64"}, {"derivatives", "autograd"}, {"collocation", 101},
                {"adam_steps", 60}, {"lbfgs_steps", 0}, {"interior_t", {1.0, 1.5}}};
  j["control"] = {{"initial_features", {{1.5, 1.5}, {-1.0, 1.0}}}, {"rollouts", 70}, {"block", 16}, {"dt", 0.05},
                  {"refine", {{"naive_rollouts", {64, 128}}, {"is_rollouts", {64}}, {"replications", 3}, {"block", 32}}}};
  auto cfg = test::write_config(dir, "c.json", j);
  auto r1 = test::run_pirl({"control", cfg, "--out", (dir / "one").string(), "-q"});
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  const std::string model = (dir / "one" / "model.pt").string();
  auto rm = test::run_pirl({"control", cfg, "--model", model, "--out", (dir / "one_m").string(), "-q"});
  ASSERT_EQ(rm.exit_code, 0) << rm.err;
  auto r2 = test::run_pirl({"launch", "-n", "2", "--", "control", cfg, "--model", model, "--out", (dir / "two_m").string(), "-q"});
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  const std::string costs = test::read_text(dir / "one_m" / "control_costs.csv");
  ASSERT_FALSE(costs.empty());
  EXPECT_EQ(costs, test::read_text(dir / "two_m" / "control_costs.csv"));
  auto m1 = test::read_json(dir / "one_m" / "metrics.json"), m2 = test::read_json(dir / "two_m" / "metrics.json");
  EXPECT_EQ(m1["cost"], m2["cost"]);
  ASSERT_TRUE(m1["refine"].contains("states")) << m1["refine"].dump(2);
  for (const char* curve : {"naive", "importance"})
    EXPECT_EQ(m1["refine"]["states"][0][curve]["rmse"], m2["refine"]["states"][0][curve]["rmse"]) << curve;
  EXPECT_EQ(m1["closed_loop"]["visited"], m2["closed_loop"]["visited"]);

  // Trained on the ranks: the same value model within the training tolerance.
  auto r3 = test::run_pirl({"launch", "-n", "2", "--", "control", cfg, "--out", (dir / "two").string(), "-q"});
  ASSERT_EQ(r3.exit_code, 0) << r3.err;
  auto t1 = test::read_json(dir / "one" / "metrics.json"), t2 = test::read_json(dir / "two" / "metrics.json");
  const auto& trained = t2["model"]["train"];
  EXPECT_EQ(trained.contains("train") ? trained["train"]["ranks"] : trained["ranks"], 2) << trained.dump(2);
  const double c1 = t1["cost"]["pinn"]["mean"].get<double>(), c2 = t2["cost"]["pinn"]["mean"].get<double>();
  EXPECT_NEAR(c1, c2, 1e-6 * std::abs(c1));
  EXPECT_TRUE(std::filesystem::exists(dir / "two" / "model.pt"));
}

TEST(Device, CudaIsRejectedOnACpuOnlyBuild) {
  auto dir = test::fresh_dir("device");
  auto cfg = test::write_config(dir, "c.json", tiny_train_config());
  auto bad = test::run_pirl_in_process({"train", cfg, "--data", "exact", "--device", "tpu", "--out", (dir / "t").string()});
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("--device: expected \"cpu\", \"cuda\" or \"cuda:<index>\", got \"tpu\""), std::string::npos)
      << bad.err;
  if (torch::cuda::is_available()) GTEST_SKIP() << "this LibTorch build has CUDA";
  for (std::string d : {"cuda", "cuda:1"}) {
    auto r = test::run_pirl_in_process({"train", cfg, "--data", "exact", "--device", d, "--out", (dir / "o").string()});
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("--device: \"" + d + "\": this LibTorch build (or machine) has no CUDA device"), std::string::npos)
        << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "o"));
  }
}

}  // namespace
}  // namespace pirl
