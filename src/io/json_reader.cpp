#include "io/json_reader.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/error.hpp"
#include "io/variants.hpp"

namespace pirl::io {

std::string show(const json& v) {
  // `replace`: a message must not throw (invalid UTF-8 is rejected where it
  // enters, but a message is no place to find out).
  std::string s = v.dump(-1, ' ', false, json::error_handler_t::replace);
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

bool ObjectReader::has(const std::string& key) const {
  asked_.insert(key);
  return node_.contains(key);
}

namespace {

// Levenshtein distance with adjacent transpositions (optimal string alignment).
size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::vector<size_t>> d(a.size() + 1, std::vector<size_t>(b.size() + 1));
  for (size_t i = 0; i <= a.size(); ++i) d[i][0] = i;
  for (size_t j = 0; j <= b.size(); ++j) d[0][j] = j;
  for (size_t i = 1; i <= a.size(); ++i)
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  return d[a.size()][b.size()];
}

std::string lower(std::string s) {
  for (auto& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// True when `typed` looks like a slip for `meant`.
bool looks_like(const std::string& typed, const std::string& meant) {
  if (typed.size() > 64 || meant.size() > 64) return false;
  if (lower(typed) == lower(meant)) return true;
  // One- and two-letter keys (W, C, d, k, T, xi) are all a letter or two
  // apart: only a difference of case counts as a typo there.
  if (typed.size() <= 2 || meant.size() <= 2) return false;
  return edit_distance(typed, meant) <= 2;
}

}  // namespace

std::string ObjectReader::typo_of(const std::string& key) const {
  for (auto it = node_.begin(); it != node_.end(); ++it)
    if (!used_.count(it.key()) && !asked_.count(it.key()) && looks_like(it.key(), key)) return it.key();
  return {};
}

std::string ObjectReader::missing(const std::string& key) const {
  // A look-alike of the missing key is likely a typo of it; it may also be a
  // valid key not read yet (max beside a missing min), so it is a hint only.
  const std::string typo = typo_of(key);
  return "required key is missing" + (typo.empty() ? std::string() : " (found \"" + typo + "\": a typo?)");
}

const json& ObjectReader::raw(const std::string& key) {
  if (!has(key)) throw_input(path_of(key), missing(key));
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

long long ObjectReader::integer_value(const std::string& key, long long lo, long long hi, bool range) {
  const json& v = raw(key);
  auto fail = [&]() {
    std::ostringstream s;
    s << "expected an integer";
    if (range) s << " in [" << lo << ", " << hi << "]";
    s << ", got " << type_name(v) << " " << show(v);
    throw_input(path_of(key), s.str());
  };
  auto out_of_range = [&]() {
    std::ostringstream s;
    s << "expected an integer in [" << lo << ", " << hi << "], got " << show(v);
    throw_input(path_of(key), s.str());
  };
  long long i = 0;
  if (v.is_number_unsigned()) {
    // Beyond long long (e.g. 2^64 - 1): reject instead of wrapping to -1.
    const auto u = v.get<unsigned long long>();
    if (u > (unsigned long long)std::numeric_limits<long long>::max()) out_of_range();
    i = (long long)u;
  } else if (v.is_number_integer()) {
    i = v.get<long long>();
  } else if (v.is_number_float()) {
    const double d = v.get<double>();
    if (!std::isfinite(d) || d != std::floor(d)) fail();
    if (std::abs(d) >= 9e15) {  // integral, but beyond exactly representable integers
      if (range) out_of_range();
      fail();
    }
    i = (long long)d;
  } else {
    fail();
  }
  if (i < lo || i > hi) {
    if (!range) fail();
    out_of_range();
  }
  record(key, i);
  return i;
}

long long ObjectReader::integer(const std::string& key) {
  return integer_value(key, std::numeric_limits<long long>::min(), std::numeric_limits<long long>::max(), false);
}

long long ObjectReader::integer(const std::string& key, long long def) {
  if (!has(key)) {
    record(key, def);
    return def;
  }
  return integer(key);
}

long long ObjectReader::integer_in(const std::string& key, long long def, long long lo, long long hi) {
  if (!has(key)) {
    if (def < lo || def > hi) {
      std::ostringstream s;
      s << "required key is missing (an integer in [" << lo << ", " << hi << "])";
      throw_input(path_of(key), s.str());
    }
    record(key, def);
    return def;
  }
  return integer_value(key, lo, hi, true);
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
  std::vector<std::string> known;
  for (const auto& k : asked_)
    if (!node_.contains(k) || used_.count(k)) known.push_back(k);
  const std::string& bad = unknown.front();
  std::string hint;
  for (const auto& k : known)
    if (looks_like(bad, k)) {
      hint = "did you mean \"" + k + "\"?";
      break;
    }
  std::string detail = hint;
  if (!known.empty()) detail += (hint.empty() ? "" : " ") + std::string("known here: ") + join(known);
  throw_input(path_of(bad), "unknown key" + (detail.empty() ? std::string() : " (" + detail + ")"));
}

namespace {

std::pair<int, int> line_col(const std::string& text, size_t off) {
  off = std::min(off, text.size());
  int line = 1, col = 1;
  for (size_t i = 0; i < off; ++i) {
    if (text[i] == '\n') {
      ++line;
      col = 1;
    } else {
      ++col;
    }
  }
  return {line, col};
}

// Tracks the JSON path during parsing, to name duplicate keys.
class DuplicateKeyCheck {
 public:
  bool operator()(int /*depth*/, json::parse_event_t event, json& parsed) {
    switch (event) {
      case json::parse_event_t::object_start: frames_.push_back({true, {}, {}, 0}); break;
      case json::parse_event_t::array_start: frames_.push_back({false, {}, {}, 0}); break;
      case json::parse_event_t::key: {
        Frame& f = frames_.back();
        f.key = parsed.get<std::string>();
        if (!f.keys.insert(f.key).second) throw InputError(path() + ": duplicate key (the second value would "
                                                                        "silently replace the first)");
        break;
      }
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        if (!frames_.empty()) frames_.pop_back();
        bump();
        break;
      case json::parse_event_t::value: bump(); break;
    }
    return true;
  }

 private:
  struct Frame {
    bool object;
    std::set<std::string> keys;
    std::string key;
    long index;
  };
  void bump() {
    if (!frames_.empty() && !frames_.back().object) ++frames_.back().index;
  }
  std::string path() const {
    std::string p;
    for (const auto& f : frames_) {
      if (f.object)
        p += (p.empty() ? "" : ".") + f.key;
      else
        p += "[" + std::to_string(f.index) + "]";
    }
    return p;
  }
  std::vector<Frame> frames_;
};

}  // namespace

json parse_json_text(const std::string& text, const std::string& source) {
  try {
    return json::parse(text, DuplicateKeyCheck());
  } catch (const InputError& e) {
    throw InputError(source + ": " + e.what());
  } catch (const json::parse_error& e) {
    // Translate the byte offset into line and column.
    auto [line, col] = line_col(text, e.byte > 0 ? e.byte - 1 : 0);
    std::string what = e.what();
    auto p = what.find("syntax error");
    std::ostringstream s;
    s << source << ":" << line << ":" << col << ": invalid JSON ("
      << (p == std::string::npos ? what : what.substr(p)) << ")";
    throw InputError(s.str());
  } catch (const json::exception& e) {
    // e.g. a number that overflows a double (1e999): the message quotes the
    // literal, which locates it.
    std::string what = e.what();
    auto p = what.find(']');
    std::string detail = p == std::string::npos ? what : what.substr(p + 2);
    std::string where = source;
    auto q0 = what.find('\''), q1 = what.rfind('\'');
    if (q0 != std::string::npos && q1 > q0 + 1) {
      auto at = text.find(what.substr(q0 + 1, q1 - q0 - 1));
      if (at != std::string::npos) {
        auto [line, col] = line_col(text, at);
        where += ":" + std::to_string(line) + ":" + std::to_string(col);
      }
    }
    throw InputError(where + ": invalid JSON (" + detail + ")");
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
  // A value that is not JSON becomes a string; it must be valid UTF-8, or
  // every later dump (messages, config.resolved.json) would throw.
  try {
    (void)json(assignment).dump();
  } catch (const json::type_error& e) {
    std::string what = e.what();
    auto p = what.find("invalid UTF-8");
    throw InputError("--set " + json(assignment).dump(-1, ' ', true, json::error_handler_t::replace) + ": " +
                     (p == std::string::npos ? what : what.substr(p)));
  }
  json parsed;
  try {
    parsed = json::parse(value);
  } catch (...) {
    parsed = value;
  }
  set_path(root, key, parsed, "--set " + key);
}

}  // namespace pirl::io
