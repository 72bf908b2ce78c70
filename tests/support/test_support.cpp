#include "support/test_support.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include <gtest/gtest.h>

#include "app/cli.hpp"

namespace pirl::test {

static std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string read_text(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

CliResult run_pirl(const std::vector<std::string>& args) {
  static int counter = 0;
  auto dir = std::filesystem::path(PIRL_TEST_TMP) / "cli";
  std::filesystem::create_directories(dir);
  std::string tag = std::to_string(::getpid()) + "_" + std::to_string(counter++);
  auto out = dir / ("out_" + tag), err = dir / ("err_" + tag);
  std::string cmd = quote(PIRL_BINARY);
  for (const auto& a : args) cmd += " " + quote(a);
  cmd += " >" + quote(out.string()) + " 2>" + quote(err.string());
  int status = std::system(cmd.c_str());
  CliResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = read_text(out);
  r.err = read_text(err);
  std::filesystem::remove(out);
  std::filesystem::remove(err);
  return r;
}

CliResult run_pirl_in_process(const std::vector<std::string>& args) {
  std::vector<std::string> argv_s = {"pirl"};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::ostringstream out, err;
  auto* old = std::cout.rdbuf(out.rdbuf());
  CliResult r;
  try {
    r.exit_code = app::run_cli(int(argv_s.size()), argv.data(), err);
  } catch (...) {
    std::cout.rdbuf(old);
    throw;
  }
  std::cout.rdbuf(old);
  r.out = out.str();
  r.err = err.str();
  return r;
}

std::filesystem::path fresh_dir(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string test = info ? std::string(info->test_suite_name()) + "." + info->name() : "none";
  auto dir = std::filesystem::path(PIRL_TEST_TMP) / test / name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

std::string source_path(const std::string& relative) { return std::string(PIRL_SOURCE_DIR) + "/" + relative; }

nlohmann::json read_json(const std::filesystem::path& p) { return nlohmann::json::parse(read_text(p)); }

std::string write_config(const std::filesystem::path& dir, const std::string& name, const nlohmann::json& j) {
  auto p = dir / name;
  std::ofstream(p) << j.dump(2);
  return p.string();
}

}  // namespace pirl::test
