// The run directory of one command: config.resolved.json, metrics.json and
// the command's outputs, all written atomically.
#pragma once
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

namespace pirl::io {

class RunDir {
 public:
  // Creates the folder (and parents) if needed.
  explicit RunDir(std::filesystem::path dir);

  const std::filesystem::path& path() const { return dir_; }
  std::filesystem::path file(const std::string& name) const { return dir_ / name; }

  void write_text(const std::string& name, const std::string& content) const;
  void write_json(const std::string& name, const nlohmann::json& j) const;
  // config.resolved.json: the resolved config plus seed, command and version.
  void write_resolved_config(const nlohmann::json& resolved, const std::string& command,
                             uint64_t seed, int threads) const;

 private:
  std::filesystem::path dir_;
};

}  // namespace pirl::io
