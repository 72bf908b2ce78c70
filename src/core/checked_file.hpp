// Files that verify themselves: a header with a magic string, the payload's
// size and its FNV-1a-64 checksum, then the payload. Checkpoints use it, so
// that a file truncated by a kill or damaged on disk is detected before it is
// loaded (and the previous checkpoint is used instead).
//
//   bytes 0..7   "PIRLCHK1"
//   bytes 8..15  payload size, little-endian uint64
//   bytes 16..23 FNV-1a-64 of the payload, little-endian
//   bytes 24..   payload
#pragma once
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

namespace pirl {

uint64_t fnv1a64(const void* data, size_t size);

// The file's bytes: header + payload.
std::string checked_file_bytes(const std::string& payload);

// The payload of `bytes`, or nullopt with `why` set ("truncated: 812 of 4096
// payload bytes", "checksum mismatch", "not a pirl checked file").
std::optional<std::string> checked_payload(const std::string& bytes, std::string* why);

// Reads and verifies `path`; nullopt (with `why`) when missing or corrupt.
std::optional<std::string> read_checked_file(const std::filesystem::path& path, std::string* why);

// Writes `payload` to `path` atomically (temporary name, then rename). When
// `keep_previous` names a file, an existing `path` is first renamed to it, so
// that at every moment at least one complete file exists: kills between the
// two renames leave the previous one.
void write_checked_file(const std::filesystem::path& path, const std::string& payload,
                        const std::filesystem::path& keep_previous = {});

}  // namespace pirl
