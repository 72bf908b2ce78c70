// Checkpoints: the state of an interrupted run, in one file that is
//   versioned  a kind tag and a format version in its header;
//   atomic     written to a temporary name, then renamed, the one before it
//              kept as <stem>.prev<ext> (checkpoint.pt -> checkpoint.prev.pt);
//   verified   size and checksum on load (core/checked_file.hpp);
//   tied       to its run by a fingerprint (of what makes it the same run).
// Loading falls back to the previous file when the latest is missing,
// damaged or unusable; a file of another kind, version or run is refused.
// Every refusal is an InputError that says which file and why.
//
// The checked file's payload:
//   bytes 0..7    "PIRLCKPT"
//   bytes 8..23   kind tag, NUL-padded ("train", "features", "simulate")
//   bytes 24..27  format version, little-endian uint32
//   bytes 28..35  fingerprint, little-endian uint64
//   bytes 36..    the user's payload, opaque here
#pragma once
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>

namespace pirl {

struct CheckpointFormat {
  std::string kind;      // what writes it: at most 16 characters
  uint32_t version = 1;  // the payload's layout; raise it when the layout changes
};

// One checkpoint file's header and payload.
struct CheckpointRecord {
  CheckpointFormat format;
  uint64_t fingerprint = 0;
  std::string payload;
};

// The bytes of a checkpoint inside its checked file, and back: nullopt with
// `why` when the bytes are not a checkpoint.
std::string checkpoint_payload_bytes(const CheckpointRecord& r);
std::optional<CheckpointRecord> parse_checkpoint(const std::string& bytes, std::string* why);

// Reads and verifies one file (no kind, version or fingerprint check);
// nullopt with `why` when missing, damaged or not a checkpoint.
std::optional<CheckpointRecord> read_checkpoint(const std::filesystem::path& path, std::string* why);

// <stem>.prev<ext> beside `path`.
std::filesystem::path previous_checkpoint_path(const std::filesystem::path& path);

struct LoadedCheckpoint {
  std::string payload;
  std::filesystem::path path;  // the file it came from
  std::string passed_over;     // why the latest was not used ("checkpoint.pt: checksum mismatch ..."), or empty
};

class CheckpointFile {
 public:
  CheckpointFile(std::filesystem::path path, CheckpointFormat format);
  const std::filesystem::path& path() const { return path_; }
  const std::filesystem::path& previous() const { return previous_; }
  bool exists() const;  // the latest or the previous file

  // Writes `payload` atomically; the file it replaces becomes the previous.
  void save(const std::string& payload, uint64_t fingerprint) const;

  // What accepts a payload: empty when it is used, else why it is unusable
  // (e.g. it does not fit this configuration); the previous file is then tried.
  using Accept = std::function<std::string(const std::string& payload)>;
  // What a fingerprint mismatch means for the user, from the file's own.
  using Explain = std::function<std::string(uint64_t written)>;

  // The latest usable checkpoint of this run, or the previous one. Refuses
  // (InputError "--resume: ...") when neither exists ("no checkpoint"),
  // when neither is usable ("no valid checkpoint", with each file's reason),
  // and when a verified file is of another kind or format version, or
  // belongs to a different run (its fingerprint is not `fingerprint`).
  LoadedCheckpoint load(uint64_t fingerprint, const Accept& accept = {}, const Explain& explain = {}) const;

 private:
  std::filesystem::path path_, previous_;
  CheckpointFormat format_;
};

}  // namespace pirl
