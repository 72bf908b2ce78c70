#include "io/dataset_csv.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <vector>

#include "core/atomic_file.hpp"
#include "core/error.hpp"

namespace pirl::io {

std::filesystem::path dataset_meta_path(const std::filesystem::path& csv) {
  auto p = csv;
  p.replace_extension(".meta.json");
  return p;
}

static void put(std::string& s, double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  s += buf;
}

std::string dataset_csv_text(const sampling::Dataset& d) {
  const bool as_V = d.meta.is_object() && d.meta.value("quantity", std::string()) == "V";
  std::string s;
  for (int i = 0; i < d.k; ++i) s += "xi_" + std::to_string(i + 1) + ",";
  s += "t,horizon,value,stderr,n_paths\n";
  s.reserve(s.size() + d.rows.size() * size_t(24 * (d.k + 5)));
  for (const auto& r : d.rows) {
    for (double x : r.xi) {
      put(s, x);
      s += ',';
    }
    put(s, r.t);
    s += ',';
    put(s, r.horizon);
    s += ',';
    put(s, as_V ? -r.log_value : r.value);
    s += ',';
    put(s, as_V ? r.stderr_log : r.stderr_value);
    s += ',';
    s += std::to_string(r.n_paths);
    s += '\n';
  }
  return s;
}

void write_dataset_csv(const std::filesystem::path& path, const sampling::Dataset& d) {
  nlohmann::json meta = d.meta.is_object() ? d.meta : nlohmann::json::object();
  meta["problem"] = reduction::to_string(d.problem);
  meta["k"] = d.k;
  meta["rows"] = d.rows.size();
  meta["columns"] = nlohmann::json::array();
  for (int i = 0; i < d.k; ++i) meta["columns"].push_back("xi_" + std::to_string(i + 1));
  for (const char* c : {"t", "horizon", "value", "stderr", "n_paths"}) meta["columns"].push_back(c);
  write_file_atomic(path, dataset_csv_text(d));
  write_file_atomic(dataset_meta_path(path), meta.dump(2) + "\n");
}

namespace {

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (c == ',') {
      out.push_back(cur);
      cur.clear();
    } else if (c != '\r') {
      cur += c;
    }
  }
  out.push_back(cur);
  for (auto& f : out) {  // trim blanks
    size_t a = f.find_first_not_of(" \t"), b = f.find_last_not_of(" \t");
    f = a == std::string::npos ? std::string() : f.substr(a, b - a + 1);
  }
  return out;
}

}  // namespace

sampling::Dataset read_dataset_csv(const std::filesystem::path& path, int expected_k) {
  const std::string file = path.string();
  std::ifstream in(path);
  if (!in) throw InputError(file + ": cannot open dataset");
  std::string line;
  if (!std::getline(in, line)) throw InputError(file + ":1: empty file, expected a header");
  auto header = split(line);
  int k = 0;
  while (k < int(header.size()) && header[size_t(k)] == "xi_" + std::to_string(k + 1)) ++k;
  const std::vector<std::string> rest = {"t", "horizon", "value", "stderr", "n_paths"};
  if (k == 0) throw InputError(file + ":1: column 1: expected feature column 'xi_1', got '" + header[0] + "'");
  for (size_t j = 0; j < rest.size(); ++j) {
    const size_t c = size_t(k) + j;
    if (c >= header.size())
      throw InputError(file + ":1: missing column '" + rest[j] + "' (expected column " + std::to_string(c + 1) + ")");
    if (header[c] != rest[j])
      throw InputError(file + ":1: column " + std::to_string(c + 1) + ": expected '" + rest[j] + "', got '" +
                       header[c] + "'");
  }
  if (header.size() != size_t(k) + rest.size())
    throw InputError(file + ":1: column " + std::to_string(k + rest.size() + 1) + ": unexpected column '" +
                     header[size_t(k) + rest.size()] + "'");
  if (expected_k >= 0 && k != expected_k)
    throw InputError(file + ":1: expected " + std::to_string(expected_k) + " feature columns (xi_1..xi_" +
                     std::to_string(expected_k) + "), got " + std::to_string(k));

  sampling::Dataset d;
  d.k = k;
  auto meta_path = dataset_meta_path(path);
  if (std::filesystem::exists(meta_path)) {
    std::ifstream m(meta_path);
    std::stringstream ss;
    ss << m.rdbuf();
    try {
      d.meta = nlohmann::json::parse(ss.str());
    } catch (const nlohmann::json::exception& e) {
      throw InputError(meta_path.string() + ": not valid JSON: " + e.what());
    }
    if (d.meta.value("problem", std::string("value")) == "safety") d.problem = reduction::ProblemKind::safety;
  }
  const std::string quantity = d.meta.is_object() ? d.meta.value("quantity", std::string()) : std::string();
  const size_t ncol = size_t(k) + rest.size();
  int64_t lineno = 1;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line == "\r") continue;
    auto f = split(line);
    const std::string where = file + ":" + std::to_string(lineno);
    if (f.size() != ncol)
      throw InputError(where + ": expected " + std::to_string(ncol) + " columns, got " + std::to_string(f.size()));
    std::vector<double> v(ncol);
    for (size_t c = 0; c < ncol; ++c) {
      const std::string& name = c < size_t(k) ? header[c] : rest[c - size_t(k)];
      const char* b = f[c].c_str();
      char* e = nullptr;
      errno = 0;
      double x = std::strtod(b, &e);
      if (f[c].empty() || *e != '\0' || !std::isfinite(x))
        throw InputError(where + ": column " + std::to_string(c + 1) + " (" + name +
                         "): expected a finite number, got '" + f[c] + "'");
      v[c] = x;
    }
    sampling::DataRow r;
    r.xi.assign(v.begin(), v.begin() + k);
    r.t = v[size_t(k)];
    r.horizon = v[size_t(k) + 1];
    r.value = v[size_t(k) + 2];
    r.stderr_value = v[size_t(k) + 3];
    const double np = v[size_t(k) + 4];
    if (np < 0 || np != std::floor(np))
      throw InputError(where + ": column " + std::to_string(ncol) + " (n_paths): expected a non-negative integer, got '" +
                       f[ncol - 1] + "'");
    if (r.stderr_value < 0)
      throw InputError(where + ": column " + std::to_string(k + 4) + " (stderr): expected a value >= 0, got '" +
                       f[size_t(k) + 3] + "'");
    r.n_paths = int64_t(np);
    if (quantity == "V") {
      r.log_value = -r.value;
      r.stderr_log = r.stderr_value;
    } else if (quantity == "phi" && r.value > 0) {
      r.log_value = std::log(r.value);
      r.stderr_log = r.stderr_value / r.value;
    }
    d.rows.push_back(std::move(r));
  }
  return d;
}

}  // namespace pirl::io
