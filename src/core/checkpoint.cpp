#include "core/checkpoint.hpp"

#include <cstring>
#include <vector>

#include "core/checked_file.hpp"
#include "core/error.hpp"

namespace pirl {

namespace {

constexpr char kMagic[8] = {'P', 'I', 'R', 'L', 'C', 'K', 'P', 'T'};
constexpr size_t kKind = 16, kHeader = 8 + kKind + 4 + 8;

void put_le(std::string& s, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) s.push_back(char((v >> (8 * i)) & 0xFF));
}

uint64_t get_le(const std::string& s, size_t at, int bytes) {
  uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= uint64_t(static_cast<unsigned char>(s[at + size_t(i)])) << (8 * i);
  return v;
}

std::string hex(uint64_t v) {
  char b[24];
  std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(v));
  return b;
}

}  // namespace

std::string checkpoint_payload_bytes(const CheckpointRecord& r) {
  if (r.format.kind.empty() || r.format.kind.size() > kKind)
    throw std::invalid_argument("checkpoint kind must have 1 to 16 characters: \"" + r.format.kind + "\"");
  std::string s(kMagic, sizeof kMagic);
  s += r.format.kind;
  s.append(kKind - r.format.kind.size(), '\0');
  put_le(s, r.format.version, 4);
  put_le(s, r.fingerprint, 8);
  s += r.payload;
  return s;
}

std::optional<CheckpointRecord> parse_checkpoint(const std::string& bytes, std::string* why) {
  if (bytes.size() < kHeader || std::memcmp(bytes.data(), kMagic, sizeof kMagic) != 0) {
    if (why) *why = "not a versioned pirl checkpoint (written by an older pirl? rerun without --resume)";
    return std::nullopt;
  }
  CheckpointRecord r;
  const std::string kind = bytes.substr(8, kKind);
  r.format.kind = kind.substr(0, kind.find('\0'));
  r.format.version = uint32_t(get_le(bytes, 8 + kKind, 4));
  r.fingerprint = get_le(bytes, 8 + kKind + 4, 8);
  r.payload = bytes.substr(kHeader);
  return r;
}

std::optional<CheckpointRecord> read_checkpoint(const std::filesystem::path& path, std::string* why) {
  auto bytes = read_checked_file(path, why);
  if (!bytes) return std::nullopt;
  return parse_checkpoint(*bytes, why);
}

std::filesystem::path previous_checkpoint_path(const std::filesystem::path& path) {
  return path.parent_path() / (path.stem().string() + ".prev" + path.extension().string());
}

CheckpointFile::CheckpointFile(std::filesystem::path path, CheckpointFormat format)
    : path_(std::move(path)), previous_(previous_checkpoint_path(path_)), format_(std::move(format)) {}

bool CheckpointFile::exists() const {
  std::error_code ec;
  return std::filesystem::exists(path_, ec) || std::filesystem::exists(previous_, ec);
}

void CheckpointFile::save(const std::string& payload, uint64_t fingerprint) const {
  write_checked_file(path_, checkpoint_payload_bytes({format_, fingerprint, payload}), previous_);
}

LoadedCheckpoint CheckpointFile::load(uint64_t fingerprint, const Accept& accept, const Explain& explain) const {
  const std::string dir = path_.parent_path().string();
  if (!exists())
    throw InputError("--resume: no checkpoint in " + dir + " (neither " + path_.filename().string() + " nor " +
                     previous_.filename().string() + " exists)");
  std::vector<std::string> problems;
  for (const auto& file : {path_, previous_}) {
    const std::string name = file.filename().string();
    std::string why;
    auto rec = read_checkpoint(file, &why);
    if (!rec) {
      problems.push_back(name + ": " + why);
      continue;
    }
    if (rec->format.kind != format_.kind)
      throw InputError("--resume: " + file.string() + " is a " + rec->format.kind + " checkpoint, not a " +
                       format_.kind + " one");
    if (rec->format.version != format_.version)
      throw InputError("--resume: " + file.string() + " is a " + format_.kind + " checkpoint of format version " +
                       std::to_string(rec->format.version) + ", this pirl reads version " +
                       std::to_string(format_.version) + " (rerun without --resume)");
    if (rec->fingerprint != fingerprint)
      throw InputError("--resume: " + file.string() + " belongs to a different run (" +
                       (explain ? explain(rec->fingerprint)
                                : "fingerprint " + hex(rec->fingerprint) + ", this run's " + hex(fingerprint)) +
                       ")");
    if (accept) {
      const std::string unusable = accept(rec->payload);
      if (!unusable.empty()) {
        problems.push_back(name + ": " + unusable);
        continue;
      }
    }
    return {std::move(rec->payload), file, problems.empty() ? std::string() : problems.front()};
  }
  std::string all;
  for (const auto& p : problems) all += (all.empty() ? "" : "; ") + p;
  throw InputError("--resume: no valid checkpoint in " + dir + " (" + all + ")");
}

}  // namespace pirl
