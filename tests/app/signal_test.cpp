// SIGINT during `pirl train` and SIGTERM during `pirl simulate`, through the
// binary: the command saves a checkpoint (train) or partial statistics and its
// finished work (simulate), exits 130 / 143 saying how to resume, and the
// resumed run ends bit-identical to an uninterrupted one.
#include <algorithm>
#include <csignal>

#include <fstream>

#include <gtest/gtest.h>

#include "app/signal_support.hpp"
#include "io/dataset_csv.hpp"

namespace pirl {
namespace {

namespace sig = test::signals;

TEST(Signals, SigintDuringTrainCheckpointsAndResumesBitIdentical) {
  auto dir = test::fresh_dir("train");
  auto cfg = test::write_config(dir, "train.json", sig::train_config(1500, 50, 50));
  // Uninterrupted, in-process (the same code path as the binary).
  auto full = test::run_pirl_in_process({"train", cfg, "--data", "exact", "--out", (dir / "full").string(), "-q"});
  ASSERT_EQ(full.exit_code, 0) << full.err;

  const auto out = dir / "interrupted";
  const std::vector<std::string> args = {"train", cfg, "--data", "exact", "--out", out.string(), "-q"};
  test::PirlProcess p(args);
  ASSERT_TRUE(sig::wait_for(out / "checkpoint.pt", 120)) << "no checkpoint appeared";
  p.signal(SIGINT);
  auto r = p.wait();
  ASSERT_EQ(r.exit_code, 130) << "signal " << r.signal << "\n" << r.err;
  EXPECT_NE(r.err.find("interrupted by SIGINT during Adam at step"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("checkpoint saved: " + (out / "checkpoint.pt").string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("resume with: pirl train " + cfg + " --out " + out.string() + " --data exact --resume"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "model.pt"));  // no final result from an interrupted run

  auto resumed = test::run_pirl_in_process({"train", cfg, "--data", "exact", "--out", out.string(), "-q", "--resume"});
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  sig::expect_same_model(dir / "full" / "model.pt", out / "model.pt");
  EXPECT_GT(test::read_json(out / "metrics.json")["train"]["resumed_from"].get<int64_t>(), 0);
}

TEST(Signals, SigtermDuringSimulateSavesPartialStatisticsAndResumesBitIdentical) {
  auto dir = test::fresh_dir("simulate");
  auto j = test::read_json(test::source_path("tests/data/configs/train_ok.json"));
  j["simulate"] = {{"paths", 60000}, {"dt_sim", 0.01}, {"block", 64}};
  auto cfg = test::write_config(dir, "sim.json", j);
  auto full = test::run_pirl_in_process({"simulate", cfg, "--out", (dir / "full").string(), "-q"});
  ASSERT_EQ(full.exit_code, 0) << full.err;

  const auto out = dir / "interrupted";
  test::PirlProcess p({"simulate", cfg, "--out", out.string(), "-q"});
  ASSERT_TRUE(sig::wait_for(out, 120)) << "no run directory appeared";
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  p.signal(SIGTERM);
  auto r = p.wait();
  ASSERT_EQ(r.exit_code, 143) << "signal " << r.signal << "\n" << r.err;
  EXPECT_NE(r.err.find("simulate: interrupted by SIGTERM after"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("resume with: pirl simulate " + cfg + " --out " + out.string() + " --resume"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "dataset.csv"));
  ASSERT_TRUE(std::filesystem::exists(out / "simulate.checkpoint"));
  ASSERT_TRUE(std::filesystem::exists(out / "dataset.partial.csv"));
  auto meta = test::read_json(out / "dataset.partial.meta.json");
  EXPECT_LT(meta["partial"]["units_done"].get<int64_t>(), meta["partial"]["units"].get<int64_t>());
  // Rows of the partial statistics hold whole work units: fewer paths than
  // asked. On a loaded machine the signal can come before the first unit
  // ends; the partial file is then the header alone.
  if (meta["partial"]["units_done"].get<int64_t>() > 0) {
    auto partial = io::read_dataset_csv(out / "dataset.partial.csv");
    for (const auto& row : partial.rows) EXPECT_LE(row.n_paths, 60000);
  } else {
    const auto text = test::read_text(out / "dataset.partial.csv");
    EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 1) << text;
  }

  // The checkpoint is core/checkpoint's: with the latest damaged, a resume
  // falls back to the previous file (here a copy of it) and says so.
  std::filesystem::copy_file(out / "simulate.checkpoint", out / "simulate.prev.checkpoint");
  {
    std::fstream f(out / "simulate.checkpoint", std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(40);
    const char byte = char(f.get() ^ 0x5a);
    f.seekp(40);
    f.put(byte);
  }
  auto resumed = test::run_pirl_in_process({"simulate", cfg, "--out", out.string(), "--resume"});
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  EXPECT_NE(resumed.err.find("simulate: note: simulate.checkpoint: "), std::string::npos) << resumed.err;
  EXPECT_NE(resumed.err.find("; resuming from simulate.prev.checkpoint"), std::string::npos) << resumed.err;
  EXPECT_EQ(test::read_text(out / "dataset.csv"), test::read_text(dir / "full" / "dataset.csv"));
  EXPECT_FALSE(std::filesystem::exists(out / "simulate.checkpoint"));
  EXPECT_FALSE(std::filesystem::exists(out / "simulate.prev.checkpoint"));
  EXPECT_FALSE(std::filesystem::exists(out / "dataset.partial.csv"));
  // A resume of another run is refused.
  auto other = test::run_pirl_in_process({"simulate", cfg, "--out", out.string(), "-q", "--resume", "--seed", "9"});
  EXPECT_EQ(other.exit_code, 2) << other.err;
}

// The same for a problem module's dynamics (experiments/own/radial.pt, full
// n = 100 Monte Carlo through the batched block kernel): an interrupted and
// resumed run writes the uninterrupted run's dataset, byte for byte.
TEST(Signals, SigtermDuringModuleSimulateResumesBitIdentical) {
  auto dir = test::fresh_dir("simulate_module");
  auto j = test::read_json(test::source_path("experiments/own/radial.json"));
  j["module"] = test::source_path("experiments/own/radial.pt");
  j["grid"]["xi"] = {{{"min", 0.0}, {"max", 3.0}, {"step", 1.0}}};
  j["simulate"] = {{"mode", "full"}, {"paths", 8192}, {"dt_sim", 0.005}, {"block", 256}};
  j["evaluate"].erase("full_check");
  auto cfg = test::write_config(dir, "sim.json", j);
  auto full = test::run_pirl_in_process({"simulate", cfg, "--out", (dir / "full").string(), "-q"});
  ASSERT_EQ(full.exit_code, 0) << full.err;

  const auto out = dir / "interrupted";
  test::PirlProcess p({"simulate", cfg, "--out", out.string(), "-q"});
  ASSERT_TRUE(sig::wait_for(out, 120)) << "no run directory appeared";
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  p.signal(SIGTERM);
  auto r = p.wait();
  ASSERT_EQ(r.exit_code, 143) << "signal " << r.signal << "\n" << r.err;
  ASSERT_TRUE(std::filesystem::exists(out / "simulate.checkpoint"));
  auto resumed = test::run_pirl_in_process({"simulate", cfg, "--out", out.string(), "--resume", "-q"});
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  EXPECT_EQ(test::read_text(out / "dataset.csv"), test::read_text(dir / "full" / "dataset.csv"));
}

// features_3d.json, one restart of a [16] encoder on a 0.05 grid, with at
// most 20 Adam steps (an epoch is capped at the training states / batch):
// below checkpoint_every, so the Adam steps write one checkpoint, at their end.
nlohmann::json tiny_features_config() {
  auto j = test::read_json(test::source_path("experiments/features_3d.json"));
  j.erase("scales");
  auto& ae = j["autoencoder"];
  ae["restarts"] = 1;
  ae["encoder"] = {16};
  ae["epochs"] = 1;
  ae["iterations"] = 20;
  ae["grid_step"] = 0.05;
  return j;
}

// SIGINT during the features polish (L-BFGS after the Adam steps): the
// checkpoint stays at the end of the Adam steps (written as the polish
// starts), the run exits 130 saying --resume redoes the polish, and the
// resumed run's encoder is bit-identical to an uninterrupted run's.
TEST(Signals, SigintDuringFeaturePolishResumesBitIdentical) {
  auto dir = test::fresh_dir("features_polish");
  auto j = tiny_features_config();
  j["autoencoder"]["polish_steps"] = 200;
  j["autoencoder"]["polish_states"] = 2000;
  j["autoencoder"]["refit_steps"] = 20;
  auto cfg = test::write_config(dir, "features.json", j);
  auto full = test::run_pirl_in_process({"features", cfg, "--out", (dir / "full").string(), "-q"});
  ASSERT_EQ(full.exit_code, 0) << full.err;

  const auto out = dir / "interrupted";
  test::PirlProcess p({"features", cfg, "--out", out.string(), "-q"});
  ASSERT_TRUE(sig::wait_for(out / "checkpoint.pt", 120)) << "no checkpoint appeared";
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // into the polish
  p.signal(SIGINT);
  auto r = p.wait();
  ASSERT_EQ(r.exit_code, 130) << "signal " << r.signal << "\n" << r.err;
  EXPECT_NE(r.err.find("features: polish interrupted by SIGINT at step"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("the checkpoint holds the end of the Adam steps"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("resume with: pirl features " + cfg + " --out " + out.string()), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "encoder.pt"));
  EXPECT_FALSE(std::filesystem::exists(out / "metrics.json"));

  auto resumed = test::run_pirl_in_process({"features", cfg, "--out", out.string(), "-q", "--resume"});
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  sig::expect_same_model(dir / "full" / "encoder.pt", out / "encoder.pt");
  const auto mf = test::read_json(dir / "full" / "metrics.json"), mr = test::read_json(out / "metrics.json");
  EXPECT_EQ(mr["resumed_from"].get<int64_t>(), mf["steps"].get<int64_t>());  // the end of the Adam steps
  EXPECT_EQ(mr["polish"]["loss_after"].get<double>(), mf["polish"]["loss_after"].get<double>());
  EXPECT_EQ(mr["representation_err_pct"].get<double>(), mf["representation_err_pct"].get<double>());
}

// SIGINT during the decoder refit, after the polish: the polish's end wrote
// a checkpoint of its own (the Adam steps' end moves to checkpoint.prev.pt),
// the run exits 130 saying --resume redoes only the refit and the
// evaluation, and the resumed run skips the polish and ends bit-identical to
// an uninterrupted run. A resume that asks a different polish is exit 2.
TEST(Signals, SigintDuringFeatureRefitResumesAfterThePolish) {
  auto dir = test::fresh_dir("features_refit");
  auto j = tiny_features_config();
  auto& ae = j["autoencoder"];
  ae["polish_steps"] = 30;
  ae["polish_states"] = 1000;
  ae["polish_decoder_every"] = 20;  // one decoder fit, after iteration 20, which the checkpoint records
  ae["refit_steps"] = 3000;  // the float64 L-BFGS refit runs all of them (on 1,000 states: ~3 ms each),
  ae["refit_states"] = 1000; // long enough to interrupt
  auto cfg = test::write_config(dir, "features.json", j);
  auto full = test::run_pirl_in_process({"features", cfg, "--out", (dir / "full").string(), "-q"});
  ASSERT_EQ(full.exit_code, 0) << full.err;

  const auto out = dir / "interrupted";
  test::PirlProcess p({"features", cfg, "--out", out.string(), "-q"});
  ASSERT_TRUE(sig::wait_for(out / "checkpoint.prev.pt", 180)) << "no checkpoint after the polish appeared";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // into the refit
  p.signal(SIGINT);
  auto r = p.wait();
  ASSERT_EQ(r.exit_code, 130) << "signal " << r.signal << "\n" << r.err;
  EXPECT_NE(r.err.find("features: decoder refit interrupted by SIGINT at step"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--resume redoes only the refit and the evaluation"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("resume with: pirl features " + cfg + " --out " + out.string()), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "metrics.json"));

  // A resume that asks another polish than the checkpoint's is exit 2.
  auto refused = [&](const std::string& set, const std::string& why) {
    auto run = test::run_pirl_in_process({"features", cfg, "--out", out.string(), "-q", "--resume", "--set", set});
    EXPECT_EQ(run.exit_code, 2) << set << "\n" << run.err;
    EXPECT_NE(run.err.find(why), std::string::npos) << set << "\n" << run.err;
  };
  refused("autoencoder.polish_steps=31", "holds a polish of 30 iterations, the config asks 31");
  refused("autoencoder.polish_decoder_every=0",
          "holds a polish with a decoder fit every 20 iterations, the config asks 0");
  refused("autoencoder.polish_sampling=sobol",
          "holds a polish on subset states, the config asks \"sobol\" (autoencoder.polish_sampling)");
  {  // polish_project takes no decoder fits (a config error of its own), so both are set
    auto run = test::run_pirl_in_process({"features", cfg, "--out", out.string(), "-q", "--resume", "--set",
                                          "autoencoder.polish_decoder_every=0", "--set",
                                          "autoencoder.polish_project=true"});
    EXPECT_EQ(run.exit_code, 2) << run.err;
    EXPECT_NE(run.err.find("holds a polish without the projection, the config asks true (autoencoder.polish_project)"),
              std::string::npos)
        << run.err;
  }

  auto resumed = test::run_pirl_in_process({"features", cfg, "--out", out.string(), "-q", "--resume"});
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  EXPECT_NE(resumed.err.find("the checkpoint holds the finished polish (30 L-BFGS iterations)"), std::string::npos)
      << resumed.err;
  sig::expect_same_model(dir / "full" / "encoder.pt", out / "encoder.pt");
  const auto mf = test::read_json(dir / "full" / "metrics.json"), mr = test::read_json(out / "metrics.json");
  EXPECT_FALSE(mf["polish"]["project"].get<bool>());
  EXPECT_FALSE(mr["polish"]["project"].get<bool>());
  EXPECT_EQ(mr["polish"]["iterations"].get<int64_t>(), mf["polish"]["iterations"].get<int64_t>());
  EXPECT_EQ(mr["polish"]["loss_before"].get<double>(), mf["polish"]["loss_before"].get<double>());
  EXPECT_EQ(mr["polish"]["loss_after"].get<double>(), mf["polish"]["loss_after"].get<double>());
  ASSERT_EQ(mf["polish"]["decoder_fits"].size(), 1u);
  EXPECT_EQ(mf["polish"]["decoder_fits"][0]["step"].get<int64_t>(), mf["steps"].get<int64_t>() + 20);
  EXPECT_EQ(mr["polish"]["decoder_fits"], mf["polish"]["decoder_fits"]);
  EXPECT_EQ(mr["refit"]["rc_after"].get<double>(), mf["refit"]["rc_after"].get<double>());
  EXPECT_EQ(mr["representation_err_pct"].get<double>(), mf["representation_err_pct"].get<double>());
  EXPECT_EQ(mr["reconstruction_err_pct"].get<double>(), mf["reconstruction_err_pct"].get<double>());
}

}  // namespace
}  // namespace pirl
