#include <cerrno>
#include <cstdlib>

#include "core/error.hpp"
#include "parallel/options.hpp"

namespace pirl::parallel {

namespace {

std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v ? std::string(v) : std::string();
}

// A whole decimal integer in [lo, hi], or InputError naming `what`.
long parse_int(const std::string& what, const std::string& s, long lo, long hi, const std::string& rule) {
  errno = 0;
  char* end = nullptr;
  const long v = s.empty() ? 0 : std::strtol(s.c_str(), &end, 10);
  if (s.empty() || errno != 0 || *end != '\0' || v < lo || v > hi)
    throw InputError(what + ": expected " + rule + ", got '" + s + "'");
  return v;
}

}  // namespace

ParallelSettings merge_settings(const ParallelSettings& flags) {
  ParallelSettings s;
  s.rank = flags.rank.empty() ? env("RANK") : flags.rank;
  s.world_size = flags.world_size.empty() ? env("WORLD_SIZE") : flags.world_size;
  s.master_addr = flags.master_addr.empty() ? env("MASTER_ADDR") : flags.master_addr;
  s.master_port = flags.master_port.empty() ? env("MASTER_PORT") : flags.master_port;
  s.rendezvous = flags.rendezvous.empty() ? env("PIRL_RENDEZVOUS") : flags.rendezvous;
  return s;
}

ParallelOptions resolve(const ParallelSettings& s) {
  ParallelOptions o;
  if (s.world_size.empty()) {
    if (!s.rank.empty() && s.rank != "0")
      throw InputError("RANK (--rank): " + s.rank + " given without WORLD_SIZE (--world-size)");
    return o;  // single process
  }
  o.world_size = int(parse_int("WORLD_SIZE (--world-size)", s.world_size, 1, 4096, "an integer in 1..4096"));
  if (s.rank.empty()) {
    if (o.world_size > 1)
      throw InputError("RANK (--rank): not set, but WORLD_SIZE is " + s.world_size +
                       " (every process of a job needs its rank, 0.." + std::to_string(o.world_size - 1) + ")");
    return o;
  }
  o.rank = int(parse_int("RANK (--rank)", s.rank, 0, o.world_size - 1,
                         "an integer in 0..WORLD_SIZE-1 = 0.." + std::to_string(o.world_size - 1)));
  if (!o.distributed()) return o;
  if (!s.rendezvous.empty()) {
    o.rendezvous = s.rendezvous;
    if (o.rendezvous.rfind("file://", 0) == 0) o.rendezvous = o.rendezvous.substr(7);
    if (o.rendezvous.empty()) throw InputError("PIRL_RENDEZVOUS (--rendezvous): expected a file path, got '" + s.rendezvous + "'");
    return o;
  }
  if (s.master_addr.empty() || s.master_port.empty())
    throw InputError("WORLD_SIZE = " + std::to_string(o.world_size) +
                     " needs MASTER_ADDR and MASTER_PORT (--master-addr, --master-port) or a file rendezvous "
                     "(PIRL_RENDEZVOUS, --rendezvous FILE); `pirl launch -n N -- ...` sets them");
  o.master_addr = s.master_addr;
  o.master_port = int(parse_int("MASTER_PORT (--master-port)", s.master_port, 1, 65535, "a port in 1..65535"));
  return o;
}

}  // namespace pirl::parallel
