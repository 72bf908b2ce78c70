#include "io/json_reader.hpp"

#include <cmath>
#include <fstream>
#include <sstream>

#include "core/error.hpp"
#include "io/variants.hpp"

namespace pirl::io {

std::string show(const json& v) {
  std::string s = v.dump();
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

static const char* type_name(const json& v) {
  switch (v.type()) {
    case json::value_t::null: return "null";
    case json::value_t::boolean: return "a boolean";
    case json::value_t::string: return "a string";
    case json::value_t::array: return "an array";
    case json::value_t::object: return "an object";
    default: return "a number";
  }
}

double as_number(const json& v, const std::string& path) {
  if (!v.is_number()) throw_input(path, std::string("expected a number, got ") + type_name(v) + " " + show(v));
  double d = v.get<double>();
  if (!std::isfinite(d)) throw_input(path, "expected a finite number, got " + show(v));
  return d;
}

Eigen::MatrixXd as_matrix(const json& v, const std::string& path, std::optional<int> rows,
                          std::optional<int> cols) {
  if (!v.is_array() || v.empty())
    throw_input(path, std::string("expected a non-empty array of rows, got ") + type_name(v) + " " + show(v));
  int r = int(v.size());
  int c = -1;
  for (int i = 0; i < r; ++i) {
    const json& row = v[size_t(i)];
    std::string rp = path + "[" + std::to_string(i) + "]";
    if (!row.is_array()) throw_input(rp, std::string("expected an array (a matrix row), got ") + type_name(row));
    if (c < 0) c = int(row.size());
    if (int(row.size()) != c)
      throw_input(path, "rows have different lengths (row 0 has " + std::to_string(c) + ", row " +
                            std::to_string(i) + " has " + std::to_string(row.size()) + ")");
  }
  if (c == 0) throw_input(path, "expected non-empty rows");
  if ((rows && *rows != r) || (cols && *cols != c)) {
    std::ostringstream s;
    s << "expected " << (rows ? std::to_string(*rows) : std::string("?")) << "x"
      << (cols ? std::to_string(*cols) : std::string("?")) << ", got " << r << "x" << c;
    throw_input(path, s.str());
  }
  Eigen::MatrixXd m(r, c);
  for (int i = 0; i < r; ++i)
    for (int j = 0; j < c; ++j)
      m(i, j) = as_number(v[size_t(i)][size_t(j)],
                          path + "[" + std::to_string(i) + "][" + std::to_string(j) + "]");
  return m;
}

ObjectReader::ObjectReader(const json& node, std::string path, json* resolved)
    : node_(node), path_(std::move(path)), resolved_(resolved) {
  if (!node_.is_object())
    throw_input(path_.empty() ? "config" : path_,
                std::string("expected an object, got ") + type_name(node_) + " " + show(node_));
  if (resolved_ && !resolved_->is_object()) *resolved_ = json::object();
}

std::string ObjectReader::path_of(const std::string& key) const {
  return path_.empty() ? key : path_ + "." + key;
}

bool ObjectReader::has(const std::string& key) const { return node_.contains(key); }

const json& ObjectReader::raw(const std::string& key) {
  if (!has(key)) throw_input(path_of(key), "required key is missing");
  used_.insert(key);
  return node_.at(key);
}

void ObjectReader::record(const std::string& key, const json& value) {
  if (resolved_) (*resolved_)[key] = value;
}

ObjectReader ObjectReader::object(const std::string& key) {
  const json& v = raw(key);
  json* sub = nullptr;
  if (resolved_) {
    (*resolved_)[key] = json::object();
    sub = &(*resolved_)[key];
  }
  return ObjectReader(v, path_of(key), sub);
}

std::optional<ObjectReader> ObjectReader::optional_object(const std::string& key) {
  if (!has(key)) return std::nullopt;
  return object(key);
}

double ObjectReader::number(const std::string& key) {
  double d = as_number(raw(key), path_of(key));
  record(key, d);
  return d;
}

double ObjectReader::number(const std::string& key, double def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  return number(key);
}

double ObjectReader::positive(const std::string& key) {
  double d = number(key);
  if (!(d > 0)) throw_input(path_of(key), "expected a positive number, got " + show(node_.at(key)));
  return d;
}

double ObjectReader::positive(const std::string& key, double def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  return positive(key);
}

double ObjectReader::nonnegative(const std::string& key, double def) {
  double d = number(key, def);
  if (d < 0) throw_input(path_of(key), "expected a number >= 0, got " + show(node_.at(key)));
  return d;
}

long long ObjectReader::integer(const std::string& key) {
  const json& v = raw(key);
  if (!v.is_number_integer()) {
    if (v.is_number_float()) {
      double d = v.get<double>();
      if (std::isfinite(d) && d == std::floor(d) && std::abs(d) < 9e15) {
        record(key, (long long)d);
        return (long long)d;
      }
    }
    throw_input(path_of(key), std::string("expected an integer, got ") + type_name(v) + " " + show(v));
  }
  long long i = v.get<long long>();
  record(key, i);
  return i;
}

long long ObjectReader::integer(const std::string& key, long long def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  return integer(key);
}

long long ObjectReader::integer_in(const std::string& key, long long def, long long lo, long long hi) {
  long long i = integer(key, def);
  if (i < lo || i > hi) {
    std::ostringstream s;
    s << "expected an integer in [" << lo << ", " << hi << "], got " << i;
    throw_input(path_of(key), s.str());
  }
  return i;
}

bool ObjectReader::boolean(const std::string& key, bool def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  const json& v = raw(key);
  if (!v.is_boolean()) throw_input(path_of(key), std::string("expected true or false, got ") + type_name(v) + " " + show(v));
  record(key, v.get<bool>());
  return v.get<bool>();
}

std::string ObjectReader::string(const std::string& key) {
  const json& v = raw(key);
  if (!v.is_string()) throw_input(path_of(key), std::string("expected a string, got ") + type_name(v) + " " + show(v));
  record(key, v);
  return v.get<std::string>();
}

std::string ObjectReader::string(const std::string& key, const std::string& def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  return string(key);
}

static std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", \"" : "\"") + v[i] + "\"";
  return s;
}

std::string ObjectReader::choice(const std::string& key, const std::vector<std::string>& allowed) {
  std::string s = string(key);
  if (std::find(allowed.begin(), allowed.end(), s) == allowed.end())
    throw_input(path_of(key), "unknown value \"" + s + "\" (expected one of " + join(allowed) + ")");
  return s;
}

std::string ObjectReader::choice(const std::string& key, const std::string& def,
                                 const std::vector<std::string>& allowed) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  return choice(key, allowed);
}

std::vector<double> ObjectReader::numbers(const std::string& key) {
  const json& v = raw(key);
  if (!v.is_array()) throw_input(path_of(key), std::string("expected an array of numbers, got ") + type_name(v) + " " + show(v));
  std::vector<double> out;
  for (size_t i = 0; i < v.size(); ++i)
    out.push_back(as_number(v[i], path_of(key) + "[" + std::to_string(i) + "]"));
  record(key, out);
  return out;
}

std::vector<double> ObjectReader::numbers(const std::string& key, const std::vector<double>& def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  return numbers(key);
}

std::vector<long long> ObjectReader::integers(const std::string& key, const std::vector<long long>& def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  const json& v = raw(key);
  if (!v.is_array()) throw_input(path_of(key), std::string("expected an array of integers, got ") + type_name(v));
  std::vector<long long> out;
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number_integer())
      throw_input(path_of(key) + "[" + std::to_string(i) + "]", "expected an integer, got " + show(v[i]));
    out.push_back(v[i].get<long long>());
  }
  record(key, out);
  return out;
}

Eigen::VectorXd ObjectReader::vector(const std::string& key, std::optional<int> size) {
  std::vector<double> v = numbers(key);
  if (size && int(v.size()) != *size)
    throw_input(path_of(key), "expected " + std::to_string(*size) + " entries, got " + std::to_string(v.size()));
  return Eigen::Map<Eigen::VectorXd>(v.data(), Eigen::Index(v.size()));
}

Eigen::MatrixXd ObjectReader::matrix(const std::string& key, std::optional<int> rows,
                                     std::optional<int> cols) {
  Eigen::MatrixXd m = as_matrix(raw(key), path_of(key), rows, cols);
  record(key, node_.at(key));
  return m;
}

void ObjectReader::finish() {
  std::vector<std::string> unknown;
  for (auto it = node_.begin(); it != node_.end(); ++it)
    if (!used_.count(it.key())) unknown.push_back(it.key());
  if (unknown.empty()) return;
  std::vector<std::string> known(used_.begin(), used_.end());
  throw_input(path_of(unknown.front()),
              "unknown key" + std::string(known.empty() ? "" : " (known here: " + join(known) + ")"));
}

json parse_json_text(const std::string& text, const std::string& source) {
  try {
    return json::parse(text);
  } catch (const json::parse_error& e) {
    // Translate the byte offset into line and column.
    size_t off = std::min(e.byte > 0 ? e.byte - 1 : 0, text.size());
    int line = 1, col = 1;
    for (size_t i = 0; i < off; ++i) {
      if (text[i] == '\n') {
        ++line;
        col = 1;
      } else {
        ++col;
      }
    }
    std::string what = e.what();
    auto p = what.find("syntax error");
    std::ostringstream s;
    s << source << ":" << line << ":" << col << ": invalid JSON ("
      << (p == std::string::npos ? what : what.substr(p)) << ")";
    throw InputError(s.str());
  } catch (const json::exception& e) {
    // e.g. a number that overflows a double (1e999).
    std::string what = e.what();
    auto p = what.find(']');
    throw InputError(source + ": invalid JSON (" + (p == std::string::npos ? what : what.substr(p + 2)) + ")");
  }
}

json read_json_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open file");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  if (text.find_first_not_of(" \t\r\n") == std::string::npos) throw InputError(path + ": file is empty");
  return parse_json_text(text, path);
}

void apply_override(json& root, const std::string& assignment) {
  auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw InputError("--set " + assignment + ": expected key.path=value");
  std::string key = assignment.substr(0, eq), value = assignment.substr(eq + 1);
  json parsed;
  try {
    parsed = json::parse(value);
  } catch (...) {
    parsed = value;
  }
  set_path(root, key, parsed, "--set " + key);
}

}  // namespace pirl::io
