// Crash safety of training in-process: an interrupt (the flag SIGINT sets)
// stops at the next step with a checkpoint, and resuming ends bit-identical;
// checkpoints verify their size and checksum, and a damaged latest one falls
// back to the previous.
#include <atomic>
#include <csignal>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/checked_file.hpp"
#include "core/checkpoint.hpp"
#include "core/error.hpp"
#include "support/test_support.hpp"
#include "training/tiny_problem.hpp"

namespace pirl {
namespace {

using namespace test::tiny;

void expect_same_parameters(training::TrainResult& a, training::TrainResult& b) {
  auto pa = a.field->parameters(), pb = b.field->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;
}

int64_t checkpoint_step(const std::filesystem::path& p) {
  std::string why;
  auto record = read_checkpoint(p, &why);
  if (!record) return -1;
  torch::serialize::InputArchive a;
  a.load_from(record->payload.data(), record->payload.size());
  torch::Tensor st;
  a.read("step", st);
  return st.item<int64_t>();
}

void checked_file_detects_truncation_and_damage() {
  const std::string payload = "checkpoint bytes \x01\x02";
  auto bytes = checked_file_bytes(payload);
  std::string why;
  EXPECT_EQ(*checked_payload(bytes, &why), payload);
  EXPECT_FALSE(checked_payload(bytes.substr(0, bytes.size() - 3), &why));
  EXPECT_NE(why.find("truncated"), std::string::npos) << why;
  auto damaged = bytes;
  damaged[damaged.size() - 2] ^= 0x10;
  EXPECT_FALSE(checked_payload(damaged, &why));
  EXPECT_NE(why.find("checksum mismatch"), std::string::npos) << why;
  EXPECT_FALSE(checked_payload("", &why));
  EXPECT_FALSE(checked_payload("PK\x03\x04 a zip", &why));
  // Rotation keeps the previous file.
  auto dir = test::fresh_dir("rot");
  write_checked_file(dir / "a", "one", dir / "a.prev");
  write_checked_file(dir / "a", "two", dir / "a.prev");
  EXPECT_EQ(*read_checked_file(dir / "a", &why), "two");
  EXPECT_EQ(*read_checked_file(dir / "a.prev", &why), "one");
}

// SIGINT's flag, set before the run: it stops after its first Adam step with a
// checkpoint; again during L-BFGS; each resume ends bit-identical.
TEST(TrainInterrupt, StopsWithACheckpointAndResumesBitIdentical) {
  auto d = domain();
  auto ds = data(d);
  auto o = options();
  auto full = training::train(d, ds, o, ctx(), {test::fresh_dir("full")});

  auto dir = test::fresh_dir("int");
  std::atomic<int> flag{SIGINT};
  try {
    training::train(d, ds, o, ctx(&flag), {dir});
    ADD_FAILURE() << "not interrupted";
  } catch (const Interrupted& e) {
    EXPECT_EQ(e.signal(), SIGINT);
    EXPECT_NE(std::string(e.what()).find("interrupted by SIGINT during Adam at step 1 of 50"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("checkpoint saved"), std::string::npos);
  }
  EXPECT_EQ(checkpoint_step(dir / "checkpoint.pt"), 1);
  // Into L-BFGS (stop_after 40 is inside it), then an interrupt there.
  auto part = training::train(d, ds, o, ctx(), {dir, true, 40});
  EXPECT_EQ(part.summary.steps_done, 40);
  EXPECT_THROW(training::train(d, ds, o, ctx(&flag), {dir, true, -1}), Interrupted);
  EXPECT_EQ(checkpoint_step(dir / "checkpoint.pt"), 45);
  auto rest = training::train(d, ds, o, ctx(), {dir, true, -1});
  EXPECT_EQ(rest.summary.resumed_from, 45);
  expect_same_parameters(full, rest);
}

// A damaged latest checkpoint is never loaded: the previous one is, and the
// run still ends bit-identical. With both damaged, resuming is an input error.
TEST(TrainCheckpoint, VerifiedAndDamagedLatestFallsBackToPrevious) {
  checked_file_detects_truncation_and_damage();
  auto d = domain();
  auto ds = data(d);
  auto o = options();
  auto full = training::train(d, ds, o, ctx(), {test::fresh_dir("full")});
  for (const std::string damage : {"flip", "truncate"}) {
    auto dir = test::fresh_dir(damage);
    training::train(d, ds, o, ctx(), {dir, false, 20});
    ASSERT_EQ(checkpoint_step(dir / "checkpoint.pt"), 20);
    ASSERT_EQ(checkpoint_step(dir / "checkpoint.prev.pt"), 10);
    std::string bytes = test::read_text(dir / "checkpoint.pt");
    if (damage == "flip")
      bytes[bytes.size() / 2] ^= 0x01;
    else
      bytes.resize(bytes.size() - 100);
    std::ofstream(dir / "checkpoint.pt", std::ios::binary | std::ios::trunc) << bytes;
    std::ostringstream log;
    auto c = ctx();
    c.log = &log;
    auto rest = training::train(d, ds, o, c, {dir, true, -1});
    EXPECT_EQ(rest.summary.resumed_from, 10) << damage;
    EXPECT_NE(log.str().find(damage == "flip" ? "checksum mismatch" : "truncated"), std::string::npos) << log.str();
    EXPECT_NE(log.str().find("resuming from checkpoint.prev.pt (step 10)"), std::string::npos) << log.str();
    expect_same_parameters(full, rest);
  }
  auto dir = test::fresh_dir("both");
  training::train(d, ds, o, ctx(), {dir, false, 20});
  std::ofstream(dir / "checkpoint.pt", std::ios::binary | std::ios::trunc) << "junk";
  std::ofstream(dir / "checkpoint.prev.pt", std::ios::binary | std::ios::trunc) << "";
  try {
    training::train(d, ds, o, ctx(), {dir, true, -1});
    ADD_FAILURE() << "loaded a damaged checkpoint";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("no valid checkpoint"), std::string::npos) << m;
    EXPECT_NE(m.find("checkpoint.pt: not a pirl checked file"), std::string::npos) << m;
    EXPECT_NE(m.find("checkpoint.prev.pt: empty file"), std::string::npos) << m;
  }
}

}  // namespace
}  // namespace pirl
