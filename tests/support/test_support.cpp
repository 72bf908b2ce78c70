#include "support/test_support.hpp"

#include <fcntl.h>
#include <signal.h>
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
  if (WIFSIGNALED(status)) r.signal = WTERMSIG(status);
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

PirlProcess::PirlProcess(const std::vector<std::string>& args) {
  static int counter = 0;
  auto dir = std::filesystem::path(PIRL_TEST_TMP) / "cli";
  std::filesystem::create_directories(dir);
  const std::string tag = std::to_string(::getpid()) + "_bg" + std::to_string(counter++);
  out_ = (dir / ("out_" + tag)).string();
  err_ = (dir / ("err_" + tag)).string();
  std::vector<std::string> argv_s = {PIRL_BINARY};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_ = ::fork();
  if (pid_ == 0) {
    const int o = ::open(out_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = ::open(err_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(o, 1);
    ::dup2(e, 2);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
}

PirlProcess::~PirlProcess() {
  if (pid_ > 0 && !reaped_) {
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, &status_, 0);
  }
  std::filesystem::remove(out_);
  std::filesystem::remove(err_);
}

void PirlProcess::signal(int sig) const {
  if (pid_ > 0 && !reaped_) ::kill(pid_, sig);
}

bool PirlProcess::running() {
  if (reaped_) return false;
  if (::waitpid(pid_, &status_, WNOHANG) == pid_) reaped_ = true;
  return !reaped_;
}

CliResult PirlProcess::wait() {
  if (!reaped_) {
    ::waitpid(pid_, &status_, 0);
    reaped_ = true;
  }
  CliResult r;
  if (WIFEXITED(status_)) r.exit_code = WEXITSTATUS(status_);
  if (WIFSIGNALED(status_)) r.signal = WTERMSIG(status_);
  r.out = read_text(out_);
  r.err = read_text(err_);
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
