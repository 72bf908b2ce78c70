// JSON form of a reduced model (written by `pirl reduce`, read by later stages).
#pragma once
#include <string>

#include <nlohmann/json.hpp>

#include "reduction/reduce.hpp"

namespace pirl::io {

nlohmann::json to_json(const reduction::Fit1D& f);
nlohmann::json to_json(const reduction::ReducedModel& m);
nlohmann::json to_json(const reduction::ReductionSummary& s);
nlohmann::json to_json(const systems::CostSpec& c);

reduction::Fit1D fit_from_json(const nlohmann::json& j, const std::string& path);
reduction::ReducedModel reduced_model_from_json(const nlohmann::json& j, const std::string& path);

}  // namespace pirl::io
