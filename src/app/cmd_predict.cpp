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
#include "core/device.hpp"
#include "core/error.hpp"

namespace pirl::app {

namespace {

std::string first_line(const std::string& s) {
  auto p = s.find('\n');
  return p == std::string::npos ? s : s.substr(0, p);
}

}  // namespace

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
  {
    std::ifstream probe(model_path, std::ios::binary);
    if (!probe) throw InputError(model_path + ": cannot open model file");
    if (probe.peek() == std::ifstream::traits_type::eof())
      throw InputError(model_path + ": file is empty (expected a TorchScript model.pt from pirl train)");
  }
  std::ifstream in(points);
  if (!in) throw InputError(points + ": cannot open points file");

  // The model evaluates on the run's device (--device; predict has no config).
  const c10::Device device = run_device(a.context());
  torch::jit::Module m;
  try {
    m = torch::jit::load(model_path, device);
  } catch (const c10::Error& e) {
    throw InputError(model_path + ": not a loadable TorchScript model: " + first_line(e.what_without_backtrace()));
  } catch (const std::exception& e) {
    throw InputError(model_path + ": not a loadable TorchScript model: " + first_line(e.what()));
  }
  int64_t k = 0;
  std::string output;
  // attr() on a missing attribute throws a non-c10 error; ask first.
  if (!m.hasattr("k") || !m.hasattr("output") || !m.attr("k").isInt() || !m.attr("output").isString())
    throw InputError(model_path + ": not a pirl PINN export (no int 'k' / string 'output' attributes)");
  k = m.attr("k").toInt();
  output = m.attr("output").toStringRef();
  if (k < 1 || k > 4096) throw InputError(model_path + ": attribute k = " + std::to_string(k) + " is not a feature count");
  if (output != "value_exp" && output != "safety_linear" && output != "identity")
    throw InputError(model_path + ": attribute output = \"" + output + "\" is not a pirl output transform");

  std::string header, line;
  if (!std::getline(in, header)) throw InputError(points + ":1: empty file (expected a header line)");
  std::vector<double> vals;
  int64_t rows = 0, lineno = 1;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    std::stringstream ss(line);
    std::string cell;
    int64_t cols = 0;
    while (std::getline(ss, cell, ',')) {
      ++cols;
      const std::string where = points + ":" + std::to_string(lineno) + ": column " + std::to_string(cols);
      if (cols > k + 1) break;  // reported below with the count
      const char* b = cell.c_str();
      char* e = nullptr;
      const double v = std::strtod(b, &e);
      while (e && (*e == ' ' || *e == '\t')) ++e;
      if (cell.find_first_not_of(" \t") == std::string::npos || *e != '\0' || !std::isfinite(v))
        throw InputError(where + ": expected a finite number, got '" + cell + "'");
      vals.push_back(v);
    }
    if (!line.empty() && line.back() == ',') ++cols;  // a trailing empty cell
    if (cols != k + 1)
      throw InputError(points + ":" + std::to_string(lineno) + ": expected " + std::to_string(k + 1) +
                       " columns (xi_1..xi_" + std::to_string(k) + ", t) for this model, got " + std::to_string(cols));
    ++rows;
  }
  if (rows == 0) throw InputError(points + ":" + std::to_string(lineno + 1) + ": no points after the header");
  auto X = torch::tensor(vals, torch::kFloat64).view({rows, k + 1});
  torch::NoGradGuard g;
  auto Xd = X.to(device);
  auto xi = Xd.narrow(1, 0, k), t = Xd.narrow(1, k, 1);
  torch::Tensor u, V;
  try {
    u = m.forward({xi, t}).toTensor().to(torch::kCPU, torch::kFloat64).contiguous();
    if (output == "value_exp")
      V = m.get_method("neg_log")({xi, t}).toTensor().to(torch::kCPU, torch::kFloat64).contiguous();
  } catch (const c10::Error& e) {
    throw InputError(model_path + ": the model does not evaluate forward(xi, t): " +
                     first_line(e.what_without_backtrace()));
  }
  if (u.dim() != 2 || u.size(0) != rows || u.size(1) != 1 || (V.defined() && V.sizes() != u.sizes()))
    throw InputError(model_path + ": forward(xi, t) returned shape " + c10::str(u.sizes()) + ", expected [" +
                     std::to_string(rows) + ", 1]");
  for (int64_t i = 0; i < rows; ++i)
    if (!std::isfinite(u[i][0].item<double>()))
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
