// The checkpoint facility: versioned, atomic with the previous file kept,
// verified on load with a fall back to the previous file, and precise
// refusals (no checkpoint, damaged, another kind or version, another run).
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "core/checked_file.hpp"
#include "core/checkpoint.hpp"
#include "core/error.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

const CheckpointFormat kSim{"simulate", 1};

std::string refusal(const CheckpointFile& f, uint64_t fingerprint, const CheckpointFile::Accept& accept = {},
                    const CheckpointFile::Explain& explain = {}) {
  try {
    f.load(fingerprint, accept, explain);
  } catch (const InputError& e) {
    return e.what();
  }
  ADD_FAILURE() << "loaded";
  return {};
}

void overwrite(const std::filesystem::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary | std::ios::trunc) << bytes;
}

TEST(Checkpoint, OpaquePayloadRoundTripsAndThePreviousIsKept) {
  auto dir = test::fresh_dir("ckpt_round");
  CheckpointFile f(dir / "simulate.checkpoint", kSim);
  EXPECT_EQ(f.previous(), dir / "simulate.prev.checkpoint");
  EXPECT_EQ(previous_checkpoint_path(dir / "checkpoint.pt"), dir / "checkpoint.prev.pt");
  EXPECT_FALSE(f.exists());
  const std::string one("PIRLSIM1\0\x01\xff moments", 19), two = "second state";
  f.save(one, 42);
  f.save(two, 42);
  auto c = f.load(42);
  EXPECT_EQ(c.payload, two);
  EXPECT_EQ(c.path, f.path());
  EXPECT_TRUE(c.passed_over.empty());
  std::string why;
  auto prev = read_checkpoint(f.previous(), &why);
  ASSERT_TRUE(prev) << why;
  EXPECT_EQ(prev->payload, one);
  EXPECT_EQ(prev->format.kind, "simulate");
  EXPECT_EQ(prev->format.version, 1u);
  EXPECT_EQ(prev->fingerprint, 42u);
  // Nothing but the two files is left (no temporaries).
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir), {}), 2);
}

TEST(Checkpoint, DamagedOrUnusableLatestFallsBackToThePrevious) {
  auto dir = test::fresh_dir("ckpt_fallback");
  CheckpointFile f(dir / "checkpoint.pt", kSim);
  f.save("old", 7);
  f.save("new", 7);
  std::string bytes = test::read_text(f.path());
  bytes[bytes.size() - 1] ^= 0x01;
  overwrite(f.path(), bytes);
  auto c = f.load(7);
  EXPECT_EQ(c.payload, "old");
  EXPECT_EQ(c.path, f.previous());
  EXPECT_NE(c.passed_over.find("checkpoint.pt: checksum mismatch"), std::string::npos) << c.passed_over;
  // A payload that the caller cannot use falls back too.
  f.save("newer", 7);
  f.save("newest", 7);
  auto d = f.load(7, [](const std::string& p) { return p == "newest" ? std::string("does not fit") : std::string(); });
  EXPECT_EQ(d.payload, "newer");
  EXPECT_NE(d.passed_over.find("checkpoint.pt: does not fit"), std::string::npos) << d.passed_over;
}

TEST(Checkpoint, RefusalsSayWhichFileAndWhy) {
  auto dir = test::fresh_dir("ckpt_refuse");
  CheckpointFile f(dir / "checkpoint.pt", kSim);
  std::string m = refusal(f, 1);
  EXPECT_NE(m.find("--resume: no checkpoint in " + dir.string()), std::string::npos) << m;
  EXPECT_NE(m.find("neither checkpoint.pt nor checkpoint.prev.pt exists"), std::string::npos) << m;

  overwrite(f.path(), "junk");
  overwrite(f.previous(), "");
  m = refusal(f, 1);
  EXPECT_NE(m.find("no valid checkpoint in " + dir.string()), std::string::npos) << m;
  EXPECT_NE(m.find("checkpoint.pt: not a pirl checked file"), std::string::npos) << m;
  EXPECT_NE(m.find("checkpoint.prev.pt: empty file"), std::string::npos) << m;

  // A verified file of an older layout (a checked file without the header).
  write_checked_file(f.path(), "torch archive bytes");
  m = refusal(f, 1);
  EXPECT_NE(m.find("checkpoint.pt: not a versioned pirl checkpoint"), std::string::npos) << m;

  f.save("state", 1);
  m = refusal(CheckpointFile(f.path(), {"train", 1}), 1);
  EXPECT_NE(m.find(f.path().string() + " is a simulate checkpoint, not a train one"), std::string::npos) << m;
  m = refusal(CheckpointFile(f.path(), {"simulate", 2}), 1);
  EXPECT_NE(m.find("of format version 1, this pirl reads version 2"), std::string::npos) << m;
  m = refusal(f, 2);
  EXPECT_NE(m.find(f.path().string() + " belongs to a different run (fingerprint 0000000000000001, this run's "
                                        "0000000000000002)"),
            std::string::npos)
      << m;
  m = refusal(f, 2, {}, [](uint64_t) { return std::string("config, --set or --seed changed"); });
  EXPECT_NE(m.find("belongs to a different run (config, --set or --seed changed)"), std::string::npos) << m;
  EXPECT_THROW(CheckpointFile(dir / "x", {"a kind longer than sixteen", 1}).save("p", 0), std::invalid_argument);
}

}  // namespace
}  // namespace pirl
