// The Communicator on c10d's ProcessGroupGloo: the one translation unit that
// includes the c10d headers.
#ifndef USE_C10D_GLOO  // LibTorch's CMake config usually defines it
#define USE_C10D_GLOO 1
#endif
#include <torch/csrc/distributed/c10d/FileStore.hpp>
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <netdb.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <thread>
#include <cstdlib>
#include <cstring>

#include "core/error.hpp"
#include "parallel/options.hpp"

namespace pirl::parallel {

namespace {

class GlooCommunicator final : public Communicator {
 public:
  GlooCommunicator(c10::intrusive_ptr<c10d::ProcessGroupGloo> pg, int rank, int size)
      : pg_(std::move(pg)), rank_(rank), size_(size) {}
  int rank() const override { return rank_; }
  int size() const override { return size_; }

  void allreduce_sum(double* data, size_t n) override {
    if (n == 0) return;
    auto t = at::from_blob(data, {int64_t(n)}, at::TensorOptions().dtype(at::kDouble));
    std::vector<at::Tensor> v{t};
    run(pg_->allreduce(v), "allreduce");
  }

  std::vector<double> allgather(const double* data, size_t n) override {
    std::vector<double> out(n * size_t(size_));
    if (n == 0) return out;
    auto in = at::from_blob(const_cast<double*>(data), {int64_t(n)}, at::TensorOptions().dtype(at::kDouble)).clone();
    std::vector<at::Tensor> inputs{in};
    std::vector<std::vector<at::Tensor>> outputs(1);
    for (int r = 0; r < size_; ++r) outputs[0].push_back(at::empty({int64_t(n)}, at::kDouble));
    run(pg_->allgather(outputs, inputs), "allgather");
    for (int r = 0; r < size_; ++r) std::memcpy(out.data() + size_t(r) * n, outputs[0][size_t(r)].data_ptr<double>(), n * sizeof(double));
    return out;
  }

  void barrier() override { run(pg_->barrier(), "barrier"); }

 private:
  void run(const c10::intrusive_ptr<c10d::Work>& w, const char* what) {
    try {
      w->wait();
    } catch (const std::exception& e) {
      std::string m = e.what();
      throw RuntimeFailure("rank " + std::to_string(rank_) + ": " + what + " across " + std::to_string(size_) +
                           " ranks failed (another rank died?): " + m.substr(0, m.find('\n')));
    }
  }

  c10::intrusive_ptr<c10d::ProcessGroupGloo> pg_;
  int rank_, size_;
};

// Returns once something accepts connections at host:port, or at the
// deadline (c10d then reports what is wrong). c10d's TCPStore client sleeps
// a whole second after a refused connection; when the ranks start together,
// a rank that is a little ahead of rank 0's server would put that second on
// the job's critical path. A refused probe here costs 5 ms; an accepted one
// is closed at once, which the store's server takes as a client leaving.
void wait_for_listener(const std::string& host, int port, std::chrono::milliseconds timeout) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  if (::getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &res) != 0 || !res) return;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (bool up = false; !up && std::chrono::steady_clock::now() < deadline;) {
    for (const addrinfo* a = res; a && !up; a = a->ai_next) {
      const int fd = ::socket(a->ai_family, a->ai_socktype, a->ai_protocol);
      if (fd < 0) continue;
      up = ::connect(fd, a->ai_addr, a->ai_addrlen) == 0;
      ::close(fd);
    }
    if (!up) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ::freeaddrinfo(res);
}

}  // namespace

std::unique_ptr<Communicator> connect(const ParallelOptions& o) {
  const auto timeout = std::chrono::milliseconds(int64_t(o.timeout_s * 1000));
  try {
    c10::intrusive_ptr<c10d::Store> store;
    std::string host = "127.0.0.1";
    if (!o.rendezvous.empty()) {
      store = c10::make_intrusive<c10d::FileStore>(o.rendezvous, o.world_size);
    } else {
      c10d::TCPStoreOptions so;
      so.port = uint16_t(o.master_port);
      so.isServer = o.rank == 0;
      so.numWorkers = size_t(o.world_size);
      so.waitWorkers = true;
      so.timeout = timeout;
      if (o.rank != 0) wait_for_listener(o.master_addr, o.master_port, timeout);
      store = c10::make_intrusive<c10d::TCPStore>(o.master_addr, so);
      host = o.master_addr;
    }
    store->setTimeout(timeout);
    auto opts = c10d::ProcessGroupGloo::Options::create(timeout);
    // Where Gloo listens, as in torch.distributed: GLOO_SOCKET_IFNAME if set;
    // loopback for local jobs (a loopback MASTER_ADDR, as the launcher's
    // 127.0.0.1, or a file rendezvous); else this host's name.
    const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
    const bool local = host == "localhost" || host.rfind("127.", 0) == 0 || !o.rendezvous.empty();
    opts->devices.push_back(ifname && *ifname ? c10d::ProcessGroupGloo::createDeviceForInterface(ifname)
                            : local           ? c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1")
                                              : c10d::ProcessGroupGloo::createDefaultDevice());
    opts->threads = 1;
    auto pg = c10::make_intrusive<c10d::ProcessGroupGloo>(c10::make_intrusive<c10d::PrefixStore>("pirl", store),
                                                          o.rank, o.world_size, opts);
    return std::make_unique<GlooCommunicator>(std::move(pg), o.rank, o.world_size);
  } catch (const c10::Error& e) {
    std::string m = e.what_without_backtrace();
    throw RuntimeFailure("rank " + std::to_string(o.rank) + " of " + std::to_string(o.world_size) +
                         ": joining the process group failed (" +
                         (o.rendezvous.empty() ? "MASTER_ADDR=" + o.master_addr + " MASTER_PORT=" + std::to_string(o.master_port)
                                               : "rendezvous " + o.rendezvous) +
                         "): " + m.substr(0, m.find('\n')));
  } catch (const std::exception& e) {
    std::string m = e.what();
    throw RuntimeFailure("rank " + std::to_string(o.rank) + " of " + std::to_string(o.world_size) +
                         ": joining the process group failed: " + m.substr(0, m.find('\n')));
  }
}

}  // namespace pirl::parallel
