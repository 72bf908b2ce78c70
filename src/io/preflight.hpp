// What every command checks of its experiment before it writes anything:
// the device, the resources, and (for single-run commands) the sweep it
// does not expand. The CLI and the suite's children share these.
#pragma once
#include <optional>
#include <ostream>
#include <string>

#include "io/resources.hpp"
#include "io/variants.hpp"

namespace pirl::io {

// An unusable device is an input error before anything is written: with
// `device` (--device), it replaces every config's, also in what
// config.resolved.json records; without, each config's "device" is validated.
void use_device(Experiment& ex, const std::optional<std::string>& device);

// The experiment's base config for a command that runs one config; a sweep
// is dropped, with a notice on `log` unless `quiet`.
const ExperimentConfig& single_config(const Experiment& ex, const std::string& command, bool quiet, std::ostream& log);

// Estimates memory and time of `cfg` for `opt.command` (estimate_resources)
// and throws InputError when the memory exceeds MemAvailable (or
// PIRL_MEM_AVAILABLE, a byte count: the test hook, also a way to budget below
// a shared machine's free memory), unless `force`; prints the estimate on
// `log` when it is over a minute (unless `quiet`), or the warning of --force.
void check_resources_or_throw(const ExperimentConfig& cfg, const ResourceOptions& opt, bool force, bool quiet,
                              std::ostream& log);

}  // namespace pirl::io
