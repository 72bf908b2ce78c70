// The run directory of one command: config.resolved.json, metrics.json and
// the command's outputs, all written atomically.
#pragma once
#include <filesystem>
#include <vector>
#include <string>

#include <nlohmann/json.hpp>

namespace pirl::io {

class RunDir {
 public:
  // Creates the folder (and parents) if needed.
  explicit RunDir(std::filesystem::path dir);

  const std::filesystem::path& path() const { return dir_; }
  // The path of an output file; the name is remembered for discard().
  std::filesystem::path file(const std::string& name) const;
  // A run that fails (bad input met late, a runtime failure) leaves no
  // half-written output: removes every file this RunDir handed out, and the
  // folder itself when it created it and it is then empty.
  void discard() const;

  void write_text(const std::string& name, const std::string& content) const;
  void write_json(const std::string& name, const nlohmann::json& j) const;
  // config.resolved.json: the resolved config plus seed, command and version.
  void write_resolved_config(const nlohmann::json& resolved, const std::string& command,
                             uint64_t seed, int threads) const;

 private:
  std::filesystem::path dir_;
  bool created_ = false;
  mutable std::vector<std::string> files_;
};

}  // namespace pirl::io
