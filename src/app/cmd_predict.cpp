// pirl predict MODEL.pt --points POINTS.csv [--out PRED.csv]: evaluates an
// exported PINN (TorchScript, forward(xi, t)) at the points of a CSV file
// whose columns are ξ_1..ξ_k then t (one header line). Writes the input
// columns plus `value` (φ or F) and, for value models, `V` = −log φ.
#include <cmath>
#include <fstream>
#include <iostream>
#include <sstream>

#include <torch/script.h>

#include "app/commands.hpp"
#include "core/atomic_file.hpp"
#include "core/error.hpp"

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

  torch::jit::Module m;
  try {
    m = torch::jit::load(model_path);
  } catch (const c10::Error& e) {
    throw InputError(model_path + ": not a loadable TorchScript model: " + e.what_without_backtrace());
  }
  int64_t k = 0;
  std::string output;
  try {
    k = m.attr("k").toInt();
    output = m.attr("output").toStringRef();
  } catch (const c10::Error&) {
    throw InputError(model_path + ": not a pirl PINN export (no 'k' / 'output' attributes)");
  }

  std::ifstream in(points);
  if (!in) throw InputError(points + ": cannot open");
  std::string header, line;
  if (!std::getline(in, header)) throw InputError(points + ": empty file (expected a header line)");
  std::vector<double> vals;
  int64_t rows = 0, lineno = 1;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line == "\r") continue;
    std::stringstream ss(line);
    std::string cell;
    int64_t cols = 0;
    while (std::getline(ss, cell, ',')) {
      try {
        size_t used = 0;
        double v = std::stod(cell, &used);
        if (!std::isfinite(v)) throw std::invalid_argument("non-finite");
        vals.push_back(v);
      } catch (const std::exception&) {
        throw InputError(points + ":" + std::to_string(lineno) + ": expected a number, got '" + cell + "'");
      }
      ++cols;
    }
    if (cols != k + 1)
      throw InputError(points + ":" + std::to_string(lineno) + ": expected " + std::to_string(k + 1) +
                       " columns (xi_1..xi_" + std::to_string(k) + ", t), got " + std::to_string(cols));
    ++rows;
  }
  auto X = torch::tensor(vals, torch::kFloat64).view({rows, k + 1});
  torch::NoGradGuard g;
  auto xi = X.narrow(1, 0, k), t = X.narrow(1, k, 1);
  auto u = m.forward({xi, t}).toTensor().to(torch::kFloat64).contiguous();
  torch::Tensor V;
  if (output == "value_exp") V = m.get_method("neg_log")({xi, t}).toTensor().to(torch::kFloat64).contiguous();

  std::filesystem::path out_path;
  if (p.count("predictions"))
    out_path = p["predictions"].as<std::string>();
  else if (a.out_given)
    out_path = a.out / "predictions.csv";
  else
    out_path = std::filesystem::path(points).parent_path() / "predictions.csv";
  if (out_path.has_parent_path()) std::filesystem::create_directories(out_path.parent_path());
  std::ostringstream s;
  s.precision(10);
  for (int64_t j = 0; j < k; ++j) s << "xi_" << (j + 1) << ",";
  s << "t,value" << (V.defined() ? ",V" : "") << "\n";
  for (int64_t i = 0; i < rows; ++i) {
    for (int64_t j = 0; j <= k; ++j) s << X[i][j].item<double>() << ",";
    s << u[i][0].item<double>();
    if (V.defined()) s << "," << V[i][0].item<double>();
    s << "\n";
  }
  write_file_atomic(out_path, s.str());
  std::cout << "predicted " << rows << " points with " << model_path << " (" << output << ") -> "
            << out_path.string() << "\n";
  return 0;
}

}  // namespace pirl::app
