#include "core/checked_file.hpp"

#include <cstring>
#include <fstream>
#include <sstream>
#include <system_error>

#include "core/atomic_file.hpp"
#include "core/error.hpp"

namespace pirl {

namespace {

constexpr char kMagic[8] = {'P', 'I', 'R', 'L', 'C', 'H', 'K', '1'};
constexpr size_t kHeader = 24;

void put_u64(std::string& s, uint64_t v) {
  for (int i = 0; i < 8; ++i) s.push_back(char((v >> (8 * i)) & 0xFF));
}

uint64_t get_u64(const std::string& s, size_t at) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= uint64_t(static_cast<unsigned char>(s[at + size_t(i)])) << (8 * i);
  return v;
}

}  // namespace

uint64_t fnv1a64(const void* data, size_t size) {
  const auto* p = static_cast<const unsigned char*>(data);
  uint64_t h = 0xcbf29ce484222325ULL;
  for (size_t i = 0; i < size; ++i) {
    h ^= p[i];
    h *= 0x100000001b3ULL;
  }
  return h;
}

std::string checked_file_bytes(const std::string& payload) {
  std::string s(kMagic, sizeof kMagic);
  put_u64(s, payload.size());
  put_u64(s, fnv1a64(payload.data(), payload.size()));
  s += payload;
  return s;
}

std::optional<std::string> checked_payload(const std::string& bytes, std::string* why) {
  auto fail = [&](const std::string& w) -> std::optional<std::string> {
    if (why) *why = w;
    return std::nullopt;
  };
  if (bytes.size() < kHeader || std::memcmp(bytes.data(), kMagic, sizeof kMagic) != 0)
    return fail(bytes.empty() ? "empty file" : "not a pirl checked file (bad header)");
  const uint64_t size = get_u64(bytes, 8), sum = get_u64(bytes, 16);
  if (bytes.size() - kHeader != size)
    return fail("size mismatch: " + std::to_string(bytes.size() - kHeader) + " payload bytes, the header says " +
                std::to_string(size) + (bytes.size() - kHeader < size ? " (truncated)" : ""));
  std::string payload = bytes.substr(kHeader);
  if (fnv1a64(payload.data(), payload.size()) != sum) return fail("checksum mismatch (the file is damaged)");
  return payload;
}

std::optional<std::string> read_checked_file(const std::filesystem::path& path, std::string* why) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    if (why) *why = "missing";
    return std::nullopt;
  }
  std::stringstream ss;
  ss << in.rdbuf();
  return checked_payload(ss.str(), why);
}

void write_checked_file(const std::filesystem::path& path, const std::string& payload,
                        const std::filesystem::path& keep_previous) {
  const auto tmp = temp_name_for(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw RuntimeFailure("cannot open " + tmp.string() + " for writing");
    out << checked_file_bytes(payload);
    out.flush();
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw RuntimeFailure("write failed: " + tmp.string());
    }
  }
  if (!keep_previous.empty()) {
    std::error_code ec;
    if (std::filesystem::exists(path, ec)) {
      std::filesystem::rename(path, keep_previous, ec);
      if (ec) {
        std::filesystem::remove(tmp, ec);
        throw RuntimeFailure("cannot move " + path.string() + " to " + keep_previous.string() + ": " + ec.message());
      }
    }
  }
  commit_file(tmp, path);
}

}  // namespace pirl
