#include "parallel/launch.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <thread>

#include "core/error.hpp"
#include "core/interrupt.hpp"

namespace pirl::parallel {

int free_port(const std::string& addr) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw RuntimeFailure(std::string("launch: socket: ") + std::strerror(errno));
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = 0;
  if (::inet_pton(AF_INET, addr.c_str(), &a.sin_addr) != 1) {
    ::close(fd);
    throw InputError("launch: master address '" + addr + "' is not an IPv4 address");
  }
  socklen_t len = sizeof a;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    throw RuntimeFailure("launch: no free port on " + addr + ": " + why);
  }
  ::close(fd);
  return ntohs(a.sin_port);
}

namespace {

std::string describe_status(int status) {
  if (WIFEXITED(status)) return "exited with code " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) {
    const int s = WTERMSIG(status);
    const char* name = ::strsignal(s);
    return "was killed by signal " + std::to_string(s) + (name ? " (" + std::string(name) + ")" : std::string());
  }
  return "stopped (status " + std::to_string(status) + ")";
}

}  // namespace

int launch(const LaunchOptions& o, std::ostream& err) {
  if (o.nproc < 1 || o.nproc > 256) throw InputError("launch: -n: expected 1..256 processes, got " + std::to_string(o.nproc));
  if (o.command.empty()) throw InputError("launch: no command (usage: pirl launch -n N -- <command> ...)");
  const int port = o.master_port > 0 ? o.master_port : free_port(o.master_addr);

  std::vector<char*> argv;
  for (const auto& s : o.command) argv.push_back(const_cast<char*>(s.c_str()));
  argv.push_back(nullptr);
  const pid_t launcher = ::getpid();

  std::vector<pid_t> pids(size_t(o.nproc), -1);
  std::vector<int> status(size_t(o.nproc), 0);
  std::vector<bool> alive(size_t(o.nproc), false);
  auto signal_alive = [&](int sig) {
    for (int r = 0; r < o.nproc; ++r)
      if (alive[size_t(r)]) ::kill(pids[size_t(r)], sig);
  };
  // Nothing buffered may be written twice, by the launcher and by a rank.
  std::fflush(nullptr);
  err.flush();
  for (int r = 0; r < o.nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid < 0) {
      const std::string why = std::strerror(errno);
      signal_alive(SIGKILL);
      for (int q = 0; q < r; ++q) ::waitpid(pids[size_t(q)], nullptr, 0);
      throw RuntimeFailure("launch: fork of rank " + std::to_string(r) + " failed: " + why);
    }
    if (pid == 0) {
      // Own process group: a terminal's Ctrl-C reaches the launcher only,
      // which forwards it once. The rank dies with the launcher.
      ::setpgid(0, 0);
      ::prctl(PR_SET_PDEATHSIG, SIGTERM);
      if (::getppid() != launcher) ::_exit(1);
      struct sigaction dfl {};
      dfl.sa_handler = SIG_DFL;
      ::sigaction(SIGINT, &dfl, nullptr);
      ::sigaction(SIGTERM, &dfl, nullptr);
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(o.nproc).c_str(), 1);
      ::setenv("LOCAL_WORLD_SIZE", std::to_string(o.nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", o.master_addr.c_str(), 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      ::unsetenv("PIRL_RENDEZVOUS");
      if (o.run_in_child) {
        int code = 1;
        try {
          code = o.run_in_child(o.command);
        } catch (const std::exception& e) {
          const std::string m = "pirl launch: rank " + std::to_string(r) + ": " + e.what() + "\n";
          (void)!::write(2, m.data(), m.size());
        }
        std::fflush(nullptr);
        ::_exit(code);  // the launcher's state is not this rank's to tear down
      }
      ::execvp(argv[0], argv.data());
      const std::string m = "pirl launch: rank " + std::to_string(r) + ": cannot run '" + o.command[0] +
                            "': " + std::strerror(errno) + "\n";
      (void)!::write(2, m.data(), m.size());
      ::_exit(127);
    }
    pids[size_t(r)] = pid;
    alive[size_t(r)] = true;
  }

  int running = o.nproc, forwarded = 0, failed_rank = -1;
  std::chrono::steady_clock::time_point kill_at{};
  while (running > 0) {
    int st = 0;
    const pid_t pid = ::waitpid(-1, &st, WNOHANG);
    if (pid > 0) {
      for (int r = 0; r < o.nproc; ++r)
        if (pids[size_t(r)] == pid && alive[size_t(r)]) {
          alive[size_t(r)] = false;
          status[size_t(r)] = st;
          --running;
          const bool ok = WIFEXITED(st) && WEXITSTATUS(st) == 0;
          // A rank that fails on its own (not after a signal we forwarded)
          // fails the job: stop the others.
          if (!ok && failed_rank < 0 && !forwarded) {
            failed_rank = r;
            if (running > 0) {
              err << "pirl launch: rank " << r << " (pid " << pid << ") " << describe_status(st)
                  << "; stopping the other " << running << " rank" << (running > 1 ? "s" : "") << "\n";
              signal_alive(SIGTERM);
              kill_at = std::chrono::steady_clock::now() +
                        std::chrono::milliseconds(int64_t(o.grace_s * 1000));
            }
          }
        }
      continue;
    }
    if (pid < 0 && errno != EINTR) break;
    if (const int sig = interrupt_flag().load(); sig && !forwarded && failed_rank < 0) {
      forwarded = sig;
      signal_alive(sig);
    }
    if (failed_rank >= 0 && running > 0 && std::chrono::steady_clock::now() >= kill_at) {
      signal_alive(SIGKILL);
      kill_at = std::chrono::steady_clock::now() + std::chrono::hours(1);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }

  if (failed_rank >= 0) {
    const int st = status[size_t(failed_rank)];
    err << "pirl launch: job failed: rank " << failed_rank << " of " << o.nproc << " " << describe_status(st) << "\n";
    return WIFEXITED(st) && WEXITSTATUS(st) == 2 ? 2 : 1;
  }
  if (forwarded) {
    err << "pirl launch: " << signal_name(forwarded) << " forwarded to " << o.nproc << " ranks\n";
    return 128 + forwarded;
  }
  return 0;
}

}  // namespace pirl::parallel
