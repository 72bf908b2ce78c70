#include "io/points_csv.hpp"

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <vector>

#include "core/error.hpp"

namespace pirl::io {

torch::Tensor read_points_csv(std::istream& in, const std::string& path, int64_t k) {
  std::string header, line;
  if (!std::getline(in, header)) throw InputError(path + ":1: empty file (expected a header line)");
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
      const std::string where = path + ":" + std::to_string(lineno) + ": column " + std::to_string(cols);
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
      throw InputError(path + ":" + std::to_string(lineno) + ": expected " + std::to_string(k + 1) +
                       " columns (xi_1..xi_" + std::to_string(k) + ", t) for this model, got " + std::to_string(cols));
    ++rows;
  }
  if (rows == 0) throw InputError(path + ":" + std::to_string(lineno + 1) + ": no points after the header");
  return torch::tensor(vals, torch::kFloat64).view({rows, k + 1});
}

std::string predictions_csv_text(const torch::Tensor& X, const torch::Tensor& value, const torch::Tensor& V) {
  const int64_t rows = X.size(0), k = X.size(1) - 1;
  std::ostringstream s;
  s.precision(10);
  for (int64_t j = 0; j < k; ++j) s << "xi_" << (j + 1) << ",";
  s << "t,value" << (V.defined() ? ",V" : "") << "\n";
  for (int64_t i = 0; i < rows; ++i) {
    for (int64_t j = 0; j <= k; ++j) s << X[i][j].item<double>() << ",";
    s << value[i][0].item<double>();
    if (V.defined()) s << "," << V[i][0].item<double>();
    s << "\n";
  }
  return s.str();
}

}  // namespace pirl::io
