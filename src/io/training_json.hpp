// metrics.json entries of the PINN trainer and of its evaluations.
#pragma once
#include <nlohmann/json.hpp>

#include "training/full_check.hpp"
#include "training/state_eval.hpp"
#include "training/train.hpp"

namespace pirl::io {

nlohmann::json to_json(const training::TrainSummary& s);
nlohmann::json to_json(const training::SliceError& e);
nlohmann::json to_json(const training::StateEvalSummary& s);
nlohmann::json to_json(const training::FullCheckSummary& s);
// {"ok", "rows", "checks", "findings": [{"check", "rows", "first", "message"}],
// "coverage": {...}}: the dataset's diagnostics (training/data_checks.hpp).
nlohmann::json to_json(const training::DataCheckReport& c);
// {"test": {"abs_err", "pct_err", "v_abs_err", ...}, "test_unseen": {...},
// "slices": [...], "train_s", "steps_per_s", "train": to_json(s),
// "data_checks": to_json(s.data_checks)}.
nlohmann::json train_metrics_json(const training::TrainSummary& s, const training::EvalSummary& e);

}  // namespace pirl::io
