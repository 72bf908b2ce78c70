// Closing the loop of `pirl features` (autoencoder.pipeline): pipeline::run
// on the learned features (encoder.pt, its decoder as the cost) and on the
// analytic ones, compared at the same states. Internal to pipeline/features.cpp.
#pragma once
#include <filesystem>

#include "features/learn.hpp"
#include "pipeline/features.hpp"

namespace pirl::pipeline {

struct LoopInputs {
  const io::ExperimentConfig& cfg;       // the features config
  const features::FeaturesData& data;    // its training costs bound the decoder's sensible range
  const std::filesystem::path& encoder;  // encoder.pt of the kept restart
  double sample_scale;                   // the learned map's reduction samples within this spread
};

// Writes pipeline_learned.json and pipeline_analytic.json (records, to rerun
// either alone with `pirl run`) and runs both in memory into
// pipeline_learned/ and pipeline_analytic/.
io::FeaturesLoopSummary closing_loop(const LoopInputs& in, io::FeaturesRestart& best, const io::RunDir& dir,
                                     const RunContext& ctx, const FeaturesRunOptions& opt);

}  // namespace pirl::pipeline
