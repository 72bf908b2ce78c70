#include "io/run_dir.hpp"

#include <system_error>

#include "core/atomic_file.hpp"
#include "core/error.hpp"

namespace pirl::io {

RunDir::RunDir(std::filesystem::path dir) : dir_(std::move(dir)) {
  std::error_code ec;
  std::filesystem::create_directories(dir_, ec);
  if (ec) throw RuntimeFailure("cannot create run directory " + dir_.string() + ": " + ec.message());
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
