// The collectives that pirl's algorithms need from a process group, as a small
// interface without LibTorch or c10d headers, so that the samplers (a light
// library) and the trainer can be handed one through RunContext. It lives in
// core, beside the context that holds it; the only implementation wraps
// c10d::ProcessGroupGloo (parallel/process_group.cpp), and a single-process
// run has none (RunContext::comm is null) and pays nothing.
#pragma once
#include <cstddef>
#include <vector>

namespace pirl {

class Communicator {
 public:
  virtual ~Communicator() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  // Sum over ranks, in place; every rank receives the same values.
  virtual void allreduce_sum(double* data, size_t n) = 0;
  // Every rank's `n` doubles, rank after rank (size() * n values), on every
  // rank. A pure copy: no arithmetic touches the values.
  virtual std::vector<double> allgather(const double* data, size_t n) = 0;
  virtual void barrier() = 0;
};

// The name src/app/ still uses (it reaches it through core/context.hpp);
// an alias, not an include: it can go once the CLI says pirl::Communicator.
namespace parallel {
using Communicator = pirl::Communicator;
}  // namespace parallel

}  // namespace pirl
