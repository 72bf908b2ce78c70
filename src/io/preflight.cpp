#include "io/preflight.hpp"
#include "io/device_spelling.hpp"

#include <cstdlib>

#include "core/device.hpp"
#include "core/error.hpp"

namespace pirl::io {

void use_device(Experiment& ex, const std::optional<std::string>& device) {
  auto apply = [&](ExperimentConfig& c) {
    if (device) {
      c.device = *device;
      c.resolved["device"] = *device;
    } else {
      validate_device(c.device, "device");
    }
  };
  apply(ex.base);
  for (auto& p : ex.points) apply(p.config);
}

const ExperimentConfig& single_config(const Experiment& ex, const std::string& command, bool quiet, std::ostream& log) {
  if (ex.is_sweep() && !quiet)
    log << "pirl " << command << ": note: the config's sweep (" << ex.points.size()
        << " points) is ignored; `pirl run` expands sweeps, or pin a point with --set\n";
  return ex.base;
}

void check_resources_or_throw(const ExperimentConfig& cfg, const ResourceOptions& opt, bool force, bool quiet,
                              std::ostream& log) {
  const ResourceEstimate e = estimate_resources(cfg, opt);
  double available = available_memory_bytes();
  if (const char* s = std::getenv("PIRL_MEM_AVAILABLE")) {
    char* end = nullptr;
    const double v = std::strtod(s, &end);
    if (end == s || *end != '\0' || !(v >= 0))
      throw InputError("PIRL_MEM_AVAILABLE: expected a byte count, got '" + std::string(s) + "'");
    available = v;
  }
  check_resources(e, available, force);
  if (force && available >= 0 && e.bytes() > available)
    log << "pirl " << opt.command << ": warning: --force: " << describe(e) << ", with " << format_bytes(available)
        << " available\n";
  else if (!quiet && e.seconds() > 60)
    log << "pirl " << opt.command << ": estimate: " << describe(e) << "\n";
}

}  // namespace pirl::io
