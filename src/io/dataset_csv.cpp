#include "io/dataset_csv.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <vector>

#include "core/atomic_file.hpp"
#include "core/error.hpp"
#include "io/json_reader.hpp"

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

namespace {

std::string num(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

}  // namespace

sampling::Dataset parse_dataset_csv(std::istream& in, const std::string& file, const std::string& meta_text,
                                    const std::string& meta_source, const DatasetExpectation& expect) {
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
  if (expect.k >= 0 && k != expect.k)
    throw InputError(file + ":1: expected " + std::to_string(expect.k) + " feature columns (xi_1..xi_" +
                     std::to_string(expect.k) + "), got " + std::to_string(k));

  sampling::Dataset d;
  d.k = k;
  d.source = file;
  if (!meta_text.empty()) {
    d.meta = parse_json_text(meta_text, meta_source);
    if (!d.meta.is_object()) throw InputError(meta_source + ": expected a JSON object, got " + show(d.meta));
    const auto& pr = d.meta.contains("problem") ? d.meta["problem"] : json("value");
    if (!pr.is_string() || (pr != "value" && pr != "safety"))
      throw InputError(meta_source + ": problem: expected \"value\" or \"safety\", got " + show(pr));
    if (pr == "safety") d.problem = reduction::ProblemKind::safety;
    if (d.meta.contains("quantity")) {
      const auto& q = d.meta["quantity"];
      if (!q.is_string() || (q != "phi" && q != "V" && q != "F"))
        throw InputError(meta_source + ": quantity: expected \"phi\", \"V\" or \"F\", got " + show(q));
      if ((q == "F") != (d.problem == reduction::ProblemKind::safety))
        throw InputError(meta_source + ": quantity " + show(q) + " does not fit a " +
                         reduction::to_string(d.problem) + " dataset");
    }
  }
  if (expect.check_problem && d.problem != expect.problem)
    throw InputError((meta_text.empty() ? file : meta_source) + ": a " + reduction::to_string(d.problem) +
                     " dataset, but the config is a " + reduction::to_string(expect.problem) + " problem" +
                     (meta_text.empty() ? " (no meta file: a dataset without one is a value dataset)" : ""));
  const std::string quantity = d.meta.is_object() ? d.meta.value("quantity", std::string()) : std::string();
  const bool safety = d.problem == reduction::ProblemKind::safety;
  const size_t ncol = size_t(k) + rest.size();
  // Last time and line seen for each start point (ξ), for the sort check.
  std::map<std::vector<double>, std::pair<double, int64_t>> last_t;
  int64_t lineno = 1;
  auto col = [&](size_t c) {
    const std::string& name = c < size_t(k) ? header[c] : rest[c - size_t(k)];
    return "column " + std::to_string(c + 1) + " (" + name + ")";
  };
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line == "\r") continue;
    auto f = split(line);
    const std::string where = file + ":" + std::to_string(lineno);
    if (f.size() != ncol)
      throw InputError(where + ": expected " + std::to_string(ncol) + " columns, got " + std::to_string(f.size()));
    std::vector<double> v(ncol);
    for (size_t c = 0; c < ncol; ++c) {
      const char* b = f[c].c_str();
      char* e = nullptr;
      errno = 0;
      double x = std::strtod(b, &e);
      if (f[c].empty() || *e != '\0' || !std::isfinite(x))
        throw InputError(where + ": " + col(c) + ": expected a finite number, got '" + f[c] + "'");
      v[c] = x;
    }
    sampling::DataRow r;
    r.source_line = lineno;
    r.xi.assign(v.begin(), v.begin() + k);
    r.t = v[size_t(k)];
    r.horizon = v[size_t(k) + 1];
    r.value = v[size_t(k) + 2];
    r.stderr_value = v[size_t(k) + 3];
    const double np = v[size_t(k) + 4];
    if (np < 0 || np != std::floor(np) || np > 9e15)
      throw InputError(where + ": " + col(ncol - 1) + ": expected a non-negative integer, got '" + f[ncol - 1] + "'");
    if (r.stderr_value < 0)
      throw InputError(where + ": " + col(size_t(k) + 3) + ": expected a value >= 0, got '" + f[size_t(k) + 3] + "'");
    if (expect.T > 0) {
      if (r.t < -1e-12 || r.t > expect.T * (1 + 1e-12) + 1e-12)
        throw InputError(where + ": " + col(size_t(k)) + ": t = " + num(r.t) + " is outside the config's [0, T = " +
                         num(expect.T) + "]");
      const double h = safety ? r.t : expect.T - r.t;
      if (std::abs(r.horizon - h) > 1e-9 * std::max(1.0, expect.T))
        throw InputError(where + ": " + col(size_t(k) + 1) + ": horizon " + num(r.horizon) + " does not match " +
                         (safety ? "t = " : "T - t = ") + num(h) + " of a " + reduction::to_string(d.problem) +
                         " problem with T = " + num(expect.T));
    }
    if (safety && (r.value < 0 || r.value > 1))
      throw InputError(where + ": " + col(size_t(k) + 2) + ": a safety probability must lie in [0, 1], got '" +
                       f[size_t(k) + 2] + "'");
    if (!safety && quantity != "V" && r.value < 0)
      throw InputError(where + ": " + col(size_t(k) + 2) + ": phi = E exp(-S) must be >= 0, got '" +
                       f[size_t(k) + 2] + "'");
    auto [it, fresh] = last_t.try_emplace(r.xi, r.t, lineno);
    if (!fresh) {
      if (r.t < it->second.first)
        throw InputError(where + ": " + col(size_t(k)) + ": t = " + num(r.t) + " comes after t = " +
                         num(it->second.first) + " on line " + std::to_string(it->second.second) +
                         " for the same xi (the rows of one start point must be sorted by time)");
      it->second = {r.t, lineno};
    }
    r.n_paths = int64_t(np);
    if (quantity == "V") {
      // The value column holds V̄ = −log φ̄; keep φ̄ in `value` like every
      // dataset in memory (it may underflow to 0 for costs of ~1e3, which
      // the trainer then reports).
      r.log_value = -r.value;
      r.stderr_log = r.stderr_value;
      r.value = std::exp(r.log_value);
      r.stderr_value = r.value * r.stderr_log;
    } else if (!safety) {
      // log φ̄ (−inf for φ̄ = 0, which a fit in V space then refuses).
      r.log_value = r.value > 0 ? std::log(r.value) : -std::numeric_limits<double>::infinity();
      r.stderr_log = r.value > 0 ? r.stderr_value / r.value : std::numeric_limits<double>::infinity();
    }
    d.rows.push_back(std::move(r));
  }
  if (d.rows.empty()) throw InputError(file + ":" + std::to_string(lineno + 1) + ": no data rows after the header");
  return d;
}

sampling::Dataset read_dataset_csv(const std::filesystem::path& path, const DatasetExpectation& expect) {
  const std::string file = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(file + ": cannot open dataset");
  std::string meta;
  auto meta_path = dataset_meta_path(path);
  if (std::filesystem::exists(meta_path)) {
    std::ifstream m(meta_path, std::ios::binary);
    if (!m) throw InputError(meta_path.string() + ": cannot open");
    std::stringstream ss;
    ss << m.rdbuf();
    meta = ss.str();
    if (meta.find_first_not_of(" \t\r\n") == std::string::npos)
      throw InputError(meta_path.string() + ": file is empty (expected the dataset's meta JSON)");
  }
  return parse_dataset_csv(in, file, meta, meta_path.string(), expect);
}

sampling::Dataset read_dataset_csv(const std::filesystem::path& path, int expected_k) {
  DatasetExpectation e;
  e.k = expected_k;
  return read_dataset_csv(path, e);
}

TrainData parse_train_data(const std::string& arg) {
  if (arg == "mc") return {TrainData::Source::mc, ""};
  if (arg == "exact") return {TrainData::Source::exact, ""};
  return {TrainData::Source::file, arg};
}

}  // namespace pirl::io
