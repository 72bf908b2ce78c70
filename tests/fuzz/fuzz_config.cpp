// libFuzzer target: the config loader (see harness.hpp, README "Fuzzing").
#include "fuzz/harness.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) { return pirl::fuzz::config_one(data, size); }
