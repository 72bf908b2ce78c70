#include "io/run_dir.hpp"

#include <algorithm>
#include <system_error>

#include "core/atomic_file.hpp"
#include "core/error.hpp"

namespace pirl::io {

RunDir::RunDir(std::filesystem::path dir) : dir_(std::move(dir)) {
  std::error_code ec;
  created_ = !std::filesystem::exists(dir_, ec);
  std::filesystem::create_directories(dir_, ec);
  if (ec) throw RuntimeFailure("cannot create run directory " + dir_.string() + ": " + ec.message());
}

std::filesystem::path RunDir::file(const std::string& name) const {
  if (std::find(files_.begin(), files_.end(), name) == files_.end()) files_.push_back(name);
  return dir_ / name;
}

void RunDir::discard() const {
  std::error_code ec;
  for (const auto& f : files_) std::filesystem::remove(dir_ / f, ec);
  files_.clear();
  if (created_ && std::filesystem::is_empty(dir_, ec)) std::filesystem::remove(dir_, ec);
}

void RunDir::write_text(const std::string& name, const std::string& content) const {
  write_file_atomic(file(name), content);
}

void RunDir::write_json(const std::string& name, const nlohmann::json& j) const {
  write_text(name, j.dump(2) + "\n");
}

void RunDir::write_resolved_config(const nlohmann::json& resolved, const std::string& command,
                                   uint64_t seed, int threads) const {
  nlohmann::json j = resolved;
  j["run"] = {{"command", command}, {"seed", seed}, {"threads", threads}, {"version", PIRL_VERSION}};
  write_json("config.resolved.json", j);
}

}  // namespace pirl::io
