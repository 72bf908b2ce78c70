// pirl predict MODEL.pt --points POINTS.csv [--out PRED.csv]: evaluates an
// exported PINN (TorchScript, forward(xi, t); models/exported_pinn.hpp) at
// the points of a CSV file whose columns are ξ_1..ξ_k then t (one header
// line). Writes the input columns plus `value` (φ or F) and, for value
// models, `V` = −log φ (io/points_csv.hpp).
#include <cmath>
#include <fstream>
#include <iostream>

#include "app/commands.hpp"
#include "core/atomic_file.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "io/points_csv.hpp"
#include "models/exported_pinn.hpp"

namespace pirl::app {

void add_predict_options(cxxopts::Options& o) {
  o.add_options()("model", "exported model (model.pt from pirl train)", cxxopts::value<std::string>())(
      "points", "CSV of points: columns xi_1..xi_k, t (header line first)", cxxopts::value<std::string>())(
      "predictions", "output CSV (default: predictions.csv next to --out or the points file)",
      cxxopts::value<std::string>());
}

int run_predict(const CommandArgs& a) {
  const auto& p = *a.parsed;
  // The model is the positional argument (parsed as "config" by main).
  std::string model_path = p.count("model")    ? p["model"].as<std::string>()
                           : p.count("config") ? p["config"].as<std::string>()
                                               : std::string();
  if (model_path.empty()) throw InputError("predict: give MODEL.pt (see 'pirl predict --help')");
  if (!p.count("points")) throw InputError("--points: required (CSV with columns xi_1..xi_k, t)");
  const std::string points = p["points"].as<std::string>();

  // Both files are input: check that they open before loading anything.
  models::check_exported_file(model_path);
  std::ifstream in(points);
  if (!in) throw InputError(points + ": cannot open points file");

  // The model evaluates on the run's device (--device; predict has no config).
  const c10::Device device = run_device(a.context());
  models::ExportedPinn m = models::load_exported_pinn(model_path, device);
  const torch::Tensor X = io::read_points_csv(in, points, m.k);
  const models::Prediction u = models::predict(m, X, device);
  for (int64_t i = 0; i < X.size(0); ++i)
    if (!std::isfinite(u.value[i][0].item<double>()))
      throw RuntimeFailure("predict: non-finite prediction at " + points + ":" + std::to_string(i + 2) +
                           " (line of the point, blank lines aside)");

  std::filesystem::path out_path;
  if (p.count("predictions"))
    out_path = p["predictions"].as<std::string>();
  else if (a.out_given)
    out_path = a.out / "predictions.csv";
  else
    out_path = std::filesystem::path(points).parent_path() / "predictions.csv";
  if (out_path.has_parent_path()) std::filesystem::create_directories(out_path.parent_path());
  write_file_atomic(out_path, io::predictions_csv_text(X, u.value, u.V));
  std::cout << "predicted " << X.size(0) << " points with " << model_path << " (" << enum_name(m.output) << ") -> "
            << out_path.string() << "\n";
  return 0;
}

}  // namespace pirl::app
