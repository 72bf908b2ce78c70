// Soak: `pirl train` killed with SIGKILL at 20+ random moments (start-up,
// Adam, L-BFGS, checkpoint writes), resumed each time. Every run that
// completes must end with parameters bit-identical to an uninterrupted run,
// and a resume never loads a damaged checkpoint (it verifies size and
// checksum and falls back to the previous one).
#include <csignal>
#include <random>

#include <gtest/gtest.h>

#include "app/signal_support.hpp"
#include "core/checked_file.hpp"
#include "core/timer.hpp"

namespace pirl {
namespace {

namespace sig = test::signals;

TEST(Soak, TwentySigkillsThenBitIdenticalParameters) {
  auto dir = test::fresh_dir("soak");
  auto cfg = test::write_config(dir, "train.json", sig::train_config(3000, 300, 20));
  Stopwatch clock;
  auto full = test::run_pirl({"train", cfg, "--data", "exact", "--out", (dir / "full").string(), "-q"});
  ASSERT_EQ(full.exit_code, 0) << full.err;
  const double full_s = clock.seconds();

  std::mt19937 rng(20240601);
  std::uniform_real_distribution<double> delay(0.3, std::max(1.0, 0.6 * full_s));
  int kills = 0, completed = 0, attempts = 0, fallbacks = 0, damaged_latest = 0;
  int64_t max_step_killed = 0;
  std::vector<int64_t> kill_steps;
  int round = 0;
  auto out = dir / ("run" + std::to_string(round));
  while ((kills < 20 || completed == 0) && attempts < 200) {
    ++attempts;
    std::vector<std::string> args = {"train", cfg, "--data", "exact", "--out", out.string(), "-q"};
    const bool resume = std::filesystem::exists(out / "checkpoint.pt") || std::filesystem::exists(out / "checkpoint.prev.pt");
    if (resume) args.push_back("--resume");
    test::PirlProcess p(args);
    const bool kill_it = kills < 20;
    const double wait_s = delay(rng);
    Stopwatch w;
    while (w.seconds() < wait_s && p.running()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    if (kill_it && p.running()) {
      p.signal(SIGKILL);
      auto r = p.wait();
      ASSERT_EQ(r.signal, SIGKILL) << r.err;
      ++kills;
      std::string why;
      auto payload = read_checked_file(out / "checkpoint.pt", &why);
      if (!payload && std::filesystem::exists(out / "checkpoint.pt")) ++damaged_latest;
      if (payload) {  // where the run was: the step of its latest checkpoint
        torch::serialize::InputArchive a;
        a.load_from(payload->data(), payload->size());
        torch::Tensor st;
        a.read("step", st);
        kill_steps.push_back(st.item<int64_t>());
      } else {
        kill_steps.push_back(-1);  // before the first checkpoint (start-up or the first 20 steps)
      }
      continue;
    }
    auto r = p.wait();
    ASSERT_EQ(r.exit_code, 0) << "attempt " << attempts << (resume ? " (resumed)" : "") << "\n" << r.err;
    if (r.err.find("resuming from checkpoint.prev.pt") != std::string::npos) ++fallbacks;
    sig::expect_same_model(dir / "full" / "model.pt", out / "model.pt");
    auto m = test::read_json(out / "metrics.json");
    max_step_killed = std::max<int64_t>(max_step_killed, m["train"]["resumed_from"].get<int64_t>());
    ++completed;
    // Start a fresh run directory if more kills are needed.
    out = dir / ("run" + std::to_string(++round));
  }
  EXPECT_GE(kills, 20);
  EXPECT_GE(completed, 1);
  RecordProperty("kills", kills);
  RecordProperty("completed_runs", completed);
  RecordProperty("attempts", attempts);
  RecordProperty("fallbacks_to_previous", fallbacks);
  RecordProperty("damaged_latest_after_kill", damaged_latest);
  int in_adam = 0, in_lbfgs = 0, early = 0;
  std::string steps;
  for (int64_t st : kill_steps) {
    (st < 0 ? early : st < 3000 ? in_adam : in_lbfgs)++;
    steps += (steps.empty() ? "" : " ") + std::to_string(st);
  }
  RecordProperty("kills_before_first_checkpoint", early);
  RecordProperty("kills_in_adam", in_adam);
  RecordProperty("kills_in_lbfgs", in_lbfgs);
  std::cout << "[soak] checkpoint step at each kill (-1: none yet): " << steps << "\n";
  std::cout << "[soak] " << kills << " SIGKILLs (" << early << " before the first checkpoint, " << in_adam
            << " in Adam, " << in_lbfgs << " in L-BFGS), " << completed << " completed runs, all bit-identical; "
            << fallbacks << " resumes fell back to checkpoint.prev.pt, " << damaged_latest
            << " kills left a damaged checkpoint.pt; latest resume point step " << max_step_killed << "\n";
}

}  // namespace
}  // namespace pirl
