// libFuzzer target: the dataset CSV reader (see harness.hpp, README "Fuzzing").
#include "fuzz/harness.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) { return pirl::fuzz::dataset_one(data, size); }
