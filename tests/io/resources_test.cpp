// Resource limits: the estimator's figures follow the config, and a run that
// cannot fit (or would take months) is refused before it starts, with exit 2
// and the keys to change, unless --force.
#include <cstdlib>
#include <tuple>

#include <gtest/gtest.h>

#include "app/bad_input_corpus.hpp"
#include "core/error.hpp"
#include "io/config.hpp"
#include "io/resources.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

io::ExperimentConfig config(const std::vector<std::string>& sets = {}) {
  return io::load_config(test::source_path("tests/data/configs/train_ok.json"), sets);
}

const io::ResourceItem* item(const io::ResourceEstimate& e, const std::string& prefix) {
  for (const auto& i : e.items)
    if (i.what.rfind(prefix, 0) == 0) return &i;
  return nullptr;
}

void parses_mem_available() {
  EXPECT_DOUBLE_EQ(io::parse_mem_available("MemTotal:       24000000 kB\nMemFree:  100 kB\nMemAvailable:   "
                                           "22000000 kB\n"),
                   22000000.0 * 1024);
  EXPECT_LT(io::parse_mem_available("MemTotal: 100 kB\n"), 0);
  EXPECT_LT(io::parse_mem_available("MemAvailable: lots\n"), 0);
  EXPECT_GT(io::available_memory_bytes(), 0);  // this machine has /proc/meminfo
}

void estimates_follow_the_config() {
  io::ResourceOptions sim;
  sim.command = "simulate";
  auto base = io::estimate_resources(config(), sim);
  auto more_paths = io::estimate_resources(config({"simulate.paths=128"}), sim);
  const auto* mc = item(base, "Monte Carlo (reduced)");
  ASSERT_NE(mc, nullptr);
  EXPECT_NEAR(item(more_paths, "Monte Carlo")->seconds, 2 * mc->seconds, 1e-9 * mc->seconds);
  EXPECT_TRUE(mc->parallel);
  // Two threads halve the parallel part.
  sim.threads = 2;
  EXPECT_LT(io::estimate_resources(config({"simulate.paths=100000"}), sim).seconds(),
            0.6 * io::estimate_resources(config({"simulate.paths=100000"}), {"simulate", 1}).seconds());

  // Full-dimensional: the lifted states and per-thread path state scale with n.
  io::ResourceOptions full{"simulate", 1};
  auto f1 = io::estimate_resources(config({"simulate.mode=full"}), full);
  EXPECT_NE(item(f1, "Monte Carlo (full-dimensional)"), nullptr);

  // A dense drift matrix costs n^2; the reduction's samples cost S x n.
  auto dense = io::estimate_resources(config(), {"reduce", 1});
  ASSERT_NE(item(dense, "dense drift matrix"), nullptr);
  EXPECT_DOUBLE_EQ(item(dense, "dense drift matrix")->bytes, 3.0 * 3.0 * 24.0);
  auto s2 = io::estimate_resources(config({"reduction.samples_per_level=128"}), {"reduce", 1});
  EXPECT_DOUBLE_EQ(item(s2, "reduction")->bytes, 2 * item(dense, "reduction")->bytes);

  // Training tensors grow with the collocation points, training time with steps.
  io::ResourceOptions tr{"train", 1, "exact"};
  auto t1 = io::estimate_resources(config({"train.collocation=1000", "train.anchors=false"}), tr);
  auto t2 = io::estimate_resources(config({"train.collocation=2000", "train.anchors=false"}), tr);
  EXPECT_NEAR(item(t2, "PINN")->bytes, 2 * item(t1, "PINN")->bytes,
              0.01 * item(t1, "PINN")->bytes);
  auto t3 = io::estimate_resources(config({"train.collocation=1000", "train.anchors=false", "train.adam_steps=20"}), tr);
  EXPECT_NEAR(item(t3, "PINN")->seconds, 2 * item(t1, "PINN")->seconds, 1e-9);

  // pirl control: the closed loop scales with rollouts, the refinement with
  // its replications; a --model file drops the training items.
  auto ctl = io::load_config(test::source_path("experiments/control_3d.json"));
  auto c1 = io::estimate_resources(ctl, {"control", 1});
  ASSERT_NE(item(c1, "closed loop"), nullptr);
  ASSERT_NE(item(c1, "importance-sampling refinement"), nullptr);
  EXPECT_EQ(item(c1, "PINN") != nullptr, ctl.control.model_file.empty());
  auto ctl2 = io::load_config(test::source_path("experiments/control_3d.json"),
                              {"control.rollouts=" + std::to_string(2 * ctl.control.rollouts),
                               "control.refine.replications=" + std::to_string(2 * ctl.control.refine.replications)});
  auto c2 = io::estimate_resources(ctl2, {"control", 1});
  EXPECT_NEAR(item(c2, "closed loop")->seconds, 2 * item(c1, "closed loop")->seconds,
              1e-9 * item(c1, "closed loop")->seconds);
  EXPECT_NEAR(item(c2, "importance-sampling")->seconds, 2 * item(c1, "importance-sampling")->seconds,
              1e-9 * item(c1, "importance-sampling")->seconds);
  auto ctl_file = ctl;
  ctl_file.control.model_file = "model.pt";
  EXPECT_EQ(item(io::estimate_resources(ctl_file, {"control", 1}), "PINN"), nullptr);
  EXPECT_GT(io::estimate_resources(io::load_config(test::source_path("experiments/control_3d.json"),
                                                   {"control.rollouts=4000000000", "control.block=1000000"}),
                                   {"control", 1})
                .bytes(),
            1e11);  // the per-rollout costs of every controller

  // pirl features: the states and the autoencoder's steps.
  auto fe = io::estimate_resources(io::load_config(test::source_path("experiments/features_3d.json")), {"features", 1});
  auto fe2 = io::estimate_resources(
      io::load_config(test::source_path("experiments/features_3d.json"), {"autoencoder.epochs=40"}), {"features", 1});
  ASSERT_NE(item(fe, "feature-learning states"), nullptr);
  EXPECT_NEAR(item(fe2, "autoencoder training")->seconds, 2 * item(fe, "autoencoder training")->seconds,
              1e-9 * item(fe, "autoencoder training")->seconds);
  EXPECT_GT(item(fe, "feature-learning states")->bytes, 101.0 * 101 * 101 * 3 * 8);
  // The L-BFGS polish is its own item, linear in its iterations, and absent when off.
  auto fp = io::estimate_resources(
      io::load_config(test::source_path("experiments/features_3d.json"), {"autoencoder.polish_steps=400"}), {"features", 1});
  ASSERT_NE(item(fe, "autoencoder polish"), nullptr);
  EXPECT_NEAR(item(fp, "autoencoder polish")->seconds, 2 * item(fe, "autoencoder polish")->seconds,
              1e-9 * item(fe, "autoencoder polish")->seconds);
  auto f0 = io::estimate_resources(
      io::load_config(test::source_path("experiments/features_3d.json"), {"autoencoder.polish_steps=0"}), {"features", 1});
  EXPECT_EQ(item(f0, "autoencoder polish"), nullptr);
  // Its memory against a measurement: the [64, 64, 128, 64, 64] polish on
  // 5,000 states peaked 2.35 GB above the process's start (2026-12-15); the
  // estimate was 22 GiB and made the run need --force. Linear in the states.
  auto deep = io::estimate_resources(
      io::load_config(test::source_path("experiments/features_3d.json"),
                      {"autoencoder.encoder=[64,64,128,64,64]", "autoencoder.derivatives=autograd"}),
      {"features", 1});
  EXPECT_GT(item(deep, "autoencoder polish")->bytes, 1.5e9);
  EXPECT_LT(item(deep, "autoencoder polish")->bytes, 4.0e9);
  auto deep2 = io::estimate_resources(
      io::load_config(test::source_path("experiments/features_3d.json"),
                      {"autoencoder.encoder=[64,64,128,64,64]", "autoencoder.polish_states=10000",
                       "autoencoder.derivatives=autograd"}),
      {"features", 1});
  EXPECT_NEAR(item(deep2, "autoencoder polish")->bytes, 2 * item(deep, "autoencoder polish")->bytes,
              1e-9 * item(deep, "autoencoder polish")->bytes);

  // On the third-order jet (the default for n = 3) the same polish peaked
  // 204 MB above the same run without it (2026-12-17, /usr/bin/time's
  // maximum resident set: 526 against 322 MB; by autograd 2,648 MB).
  auto deep_jet = io::estimate_resources(
      io::load_config(test::source_path("experiments/features_3d.json"), {"autoencoder.encoder=[64,64,128,64,64]"}),
      {"features", 1});
  EXPECT_GT(item(deep_jet, "autoencoder polish")->bytes, 1.4e8);
  EXPECT_LT(item(deep_jet, "autoencoder polish")->bytes, 4.0e8);
  EXPECT_NE(item(deep_jet, "autoencoder polish")->detail.find("third-order jet"), std::string::npos);
  // A float64 polish of a float32 run: twice the bytes.
  auto deep_wide = io::estimate_resources(io::load_config(test::source_path("experiments/features_3d.json"),
                                                          {"autoencoder.encoder=[64,64,128,64,64]",
                                                           "autoencoder.polish_dtype=\"float64\""}),
                                          {"features", 1});
  EXPECT_NEAR(item(deep_wide, "autoencoder polish")->bytes, 2 * item(deep_jet, "autoencoder polish")->bytes,
              1e-9 * item(deep_jet, "autoencoder polish")->bytes);
  // The jet polish's time against measurements (2026-12-20, one thread of a
  // 2-core AMD EPYC VM with AVX-512, the jets reusing their workspace;
  // metrics.json → polish.train_s over its iterations on 5,000 states): the
  // architecture study's [16] and [64, 64, 64] (float32), and the two
  // five-layer encoders in float64 (experiments/benchmarks/polish_ab.sh).
  const std::vector<std::tuple<std::string, std::string, double>> jet_polish = {
      {"[16]", "float32", 2.216 / 200},
      {"[64,64,64]", "float32", 10.36 / 200},
      {"[16,64,128,64,16]", "float64", 1 / 5.27},
      {"[64,128,128,128,64]", "float64", 1 / 2.26}};
  for (const auto& [enc, dtype, per_iteration] : jet_polish) {
    auto e = io::estimate_resources(
        io::load_config(test::source_path("experiments/features_3d.json"),
                        {"autoencoder.restarts=1", "autoencoder.encoder=" + enc,
                         "autoencoder.polish_dtype=\"" + dtype + "\""}),
        {"features", 1});
    const double est = item(e, "autoencoder polish")->seconds / 200.0;  // features_3d polishes 200 iterations
    SCOPED_TRACE(enc);
    EXPECT_GT(est, per_iteration / 1.5);
    EXPECT_LT(est, per_iteration * 1.5);
  }

  // The decoder fits inside the polish are their own item: one per
  // polish_decoder_every iterations (at most one per 20-iteration L-BFGS
  // chunk), each polish_decoder_starts x polish_decoder_steps iterations on
  // the polish states; absent when off.
  auto fits_of = [&](std::vector<std::string> set) {
    set.push_back("autoencoder.polish_dtype=\"float64\"");
    set.push_back("autoencoder.restarts=1");
    set.push_back("autoencoder.refit_optimizer=\"lbfgs\"");  // the same fit as the polish's
    return io::estimate_resources(io::load_config(test::source_path("experiments/features_3d.json"), set),
                                  {"features", 1});
  };
  EXPECT_EQ(item(fits_of({"autoencoder.polish_steps=4000"}), "decoder fits"), nullptr);
  const auto f20fits = fits_of({"autoencoder.polish_steps=4000", "autoencoder.polish_decoder_every=200"});
  const auto* fit20 = item(f20fits, "decoder fits in the polish");
  ASSERT_NE(fit20, nullptr);
  EXPECT_NE(fit20->detail.find("20 fits x 200 L-BFGS iterations x 5000 states"), std::string::npos) << fit20->detail;
  const auto f10fits = fits_of({"autoencoder.polish_steps=200", "autoencoder.polish_decoder_every=10"});
  const auto* fit10 = item(f10fits, "decoder fits in the polish");
  ASSERT_NE(fit10, nullptr);
  EXPECT_NE(fit10->detail.find("10 fits x"), std::string::npos) << fit10->detail;  // one per chunk
  const auto three = fits_of({"autoencoder.polish_steps=4000", "autoencoder.polish_decoder_every=200",
                              "autoencoder.polish_decoder_starts=3"});
  EXPECT_GT(item(three, "decoder fits")->seconds, 2.9 * fit20->seconds);
  EXPECT_LT(item(three, "decoder fits")->seconds, 3.0 * fit20->seconds);
  EXPECT_NE(item(three, "decoder fits")->detail.find("3 starts"), std::string::npos);
  // A fit costs what a float64 refit of the same decoder costs per iteration
  // and state (it is the refit's multi-start fit, on the polish states).
  const auto* refit = item(f20fits, "decoder refit");
  ASSERT_NE(refit, nullptr);
  const double train_states = std::floor(101.0 * 101 * 101 * 0.8);
  const double per_fit_iteration = (fit20->seconds - 20 * 5000 * 1.2e-6) / (20.0 * 200 * 5000);
  const double per_refit_iteration = (refit->seconds - train_states * 1.2e-6) / (1000.0 * 20000);
  EXPECT_NEAR(per_fit_iteration, per_refit_iteration, 1e-6 * per_refit_iteration);

  // Time against measurements (2026-12-15, one thread of the 2-core AMD
  // EPYC, metrics.json's train_s and refit.train_s): Adam plus polish of the
  // architecture study's encoders, features_3d with one restart and
  // features_20d, all by nested autograd (the jet did not exist yet). The
  // single per-MAC constant used before estimated the five-layer encoders
  // 5-14x high ([16, 64, 128, 64, 16]: 49m59s).
  struct Measured {
    std::string config;
    std::vector<std::string> set;
    double train_s, refit_s;
  };
  const std::vector<Measured> measured = {
      {"features_3d.json", {"autoencoder.encoder=[16]"}, 20.6, -1},
      {"features_3d.json", {"autoencoder.encoder=[64,64,64]"}, 180.7, -1},
      {"features_3d.json", {"autoencoder.encoder=[16,64,128,64,16]"}, 371.6, -1},
      {"features_3d.json", {"autoencoder.encoder=[64,128,128,128,64]"}, 835.8, -1},
      {"features_3d.json", {"autoencoder.refit_optimizer=\"lbfgs\""}, 93.4, 33.9},  // the joint refit in float64
      {"features_20d.json", {}, 272.1, 23.6},
  };
  for (const auto& m : measured) {
    auto set = m.set;
    set.push_back("autoencoder.restarts=1");
    set.push_back("autoencoder.derivatives=autograd");
    auto e = io::estimate_resources(io::load_config(test::source_path("experiments/" + m.config), set), {"features", 1});
    const double train = item(e, "autoencoder training")->seconds + item(e, "autoencoder polish")->seconds;
    SCOPED_TRACE(m.config + (m.set.empty() ? "" : " " + m.set[0]));
    EXPECT_GT(train, m.train_s / 1.5);
    EXPECT_LT(train, m.train_s * 1.5);
    if (m.refit_s > 0) {
      ASSERT_NE(item(e, "decoder refit"), nullptr);
      EXPECT_GT(item(e, "decoder refit")->seconds, m.refit_s / 1.5);
      EXPECT_LT(item(e, "decoder refit")->seconds, m.refit_s * 1.5);
    }
  }
  // An epoch is at most one pass over the training split: features_20d's
  // 40 epochs x 100 iterations are 3,200 steps of 500 on 40,000 states.
  auto f20 = io::estimate_resources(io::load_config(test::source_path("experiments/features_20d.json")), {"features", 1});
  EXPECT_NE(item(f20, "autoencoder training")->detail.find("3200 steps"), std::string::npos)
      << item(f20, "autoencoder training")->detail;

  // A coupled safety problem's 2-D finite-difference grid is fd_points^2.
  auto safety = io::load_config(test::source_path("experiments/safety_3d.json"),
                                {"cost.C=[[-1,-1]]", "cost.d=[4]", "reference.fd_points=1001"});
  auto fd = io::estimate_resources(safety, {"reference", 1});
  ASSERT_NE(item(fd, "finite-difference reference (2-D)"), nullptr);
  EXPECT_GT(item(fd, "finite-difference reference (2-D)")->bytes, 1001.0 * 1001 * 8 * 16);
}

void refuses_what_does_not_fit() {
  // 1e6 x 1e6 start points: the dataset alone is petabytes.
  auto huge = config({"grid.xi.0.step=1e-6", "grid.xi.0.max=2.1", "grid.xi.0.min=1.1", "grid.xi.1.step=1e-6",
                      "grid.xi.1.max=2.1", "grid.xi.1.min=1.1"});
  auto e = io::estimate_resources(huge, {"simulate", 1});
  EXPECT_GT(e.bytes(), 1e15);
  try {
    io::check_resources(e, 16e9, false);
    ADD_FAILURE() << "no refusal";
  } catch (const InputError& err) {
    const std::string m = err.what();
    EXPECT_NE(m.find("resources: this run needs about"), std::string::npos) << m;
    EXPECT_NE(m.find("14.9 GiB"), std::string::npos) << m;
    EXPECT_NE(m.find("grid.xi"), std::string::npos) << m;
    EXPECT_NE(m.find("--force"), std::string::npos) << m;
  }
  EXPECT_NO_THROW(io::check_resources(e, 16e9, true));
  // Absurd path counts: memory is fine, the time is not.
  auto slow = io::estimate_resources(config({"simulate.paths=1000000000000"}), {"simulate", 1});
  EXPECT_LT(slow.bytes(), 1e9);
  EXPECT_GT(slow.seconds(), io::kMaxSeconds);
  try {
    io::check_resources(slow, 16e9, false);
    ADD_FAILURE() << "no refusal";
  } catch (const InputError& err) {
    const std::string m = err.what();
    EXPECT_NE(m.find("days"), std::string::npos) << m;
    EXPECT_NE(m.find("simulate.paths"), std::string::npos) << m;
  }
  EXPECT_NO_THROW(io::check_resources(slow, 16e9, true));
  // An ordinary run passes.
  EXPECT_NO_THROW(io::check_resources(io::estimate_resources(config(), {"run", 1}), 16e9, false));
}

// One ctest process for the library-level checks.
TEST(Resources, EstimatorAndRefusal) {
  {
    SCOPED_TRACE("MemAvailable");
    parses_mem_available();
  }
  {
    SCOPED_TRACE("estimates follow the config");
    estimates_follow_the_config();
  }
  {
    SCOPED_TRACE("refusal");
    refuses_what_does_not_fit();
  }
}

// The CLI refuses before doing anything: exit 2, the keys, no run directory
// content; through the binary it takes no longer than start-up.
TEST(Resources, CliRefusesQuicklyAndForceOverrides) {
  auto dir = test::fresh_dir("cli");
  auto cfg = test::read_json(test::source_path("tests/data/configs/train_ok.json"));
  cfg["simulate"]["paths"] = 1000000000000LL;
  auto path = test::write_config(dir, "absurd.json", cfg);
  auto out = dir / "out";
  auto r = test::run_pirl({"simulate", path, "--out", out.string(), "-q"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("simulate.paths"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--force"), std::string::npos) << r.err;
  EXPECT_TRUE(test::corpus::files_under(out).empty());

  // pirl control with an absurd rollout count: refused before training.
  auto ctl = test::run_pirl_in_process({"control", test::source_path("experiments/control_3d.json"), "--set",
                                        "control.rollouts=4000000000", "--set", "control.block=1000000", "--out", (dir / "control").string(), "-q"});
  EXPECT_EQ(ctl.exit_code, 2) << ctl.err;
  EXPECT_NE(ctl.err.find("control.rollouts"), std::string::npos) << ctl.err;
  EXPECT_TRUE(test::corpus::files_under(dir / "control").empty());

  // Memory: a tiny run refused against a budget of 1 kB, then forced.
  ASSERT_EQ(::setenv("PIRL_MEM_AVAILABLE", "1000", 1), 0);
  auto small = test::source_path("tests/data/configs/train_ok.json");
  auto refused = test::run_pirl_in_process({"reduce", small, "--out", (dir / "refused").string(), "-q"});
  auto forced = test::run_pirl_in_process({"reduce", small, "--out", (dir / "forced").string(), "-q", "--force"});
  ::unsetenv("PIRL_MEM_AVAILABLE");
  EXPECT_EQ(refused.exit_code, 2) << refused.err;
  EXPECT_NE(refused.err.find("more than the 1000 B this machine has available"), std::string::npos) << refused.err;
  EXPECT_NE(refused.err.find("reduction.samples_per_level"), std::string::npos) << refused.err;
  EXPECT_TRUE(test::corpus::files_under(dir / "refused").empty());
  EXPECT_EQ(forced.exit_code, 0) << forced.err;
  EXPECT_NE(forced.err.find("warning: --force"), std::string::npos) << forced.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "forced" / "metrics.json"));
}

}  // namespace
}  // namespace pirl
