// Validating reader for JSON config objects.
//
// Every accessor records the value it returns (defaults included) into a
// "resolved" JSON tree, which becomes config.resolved.json. finish() rejects
// keys that were never read. Errors name the JSON path, the value and the rule:
//   system.A: expected 3x3, got 3x2
#pragma once
#include <optional>
#include <set>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>

#include "core/enum_names.hpp"

namespace pirl::io {

using nlohmann::json;

class ObjectReader {
 public:
  // `node` must be an object; `resolved` receives what is read (may be null).
  ObjectReader(const json& node, std::string path, json* resolved);
  ObjectReader(ObjectReader&&) = default;

  const std::string& path() const { return path_; }
  std::string path_of(const std::string& key) const;
  bool has(const std::string& key) const;
  // Raw access (marks the key as used); throws if missing.
  const json& raw(const std::string& key);

  ObjectReader object(const std::string& key);
  std::optional<ObjectReader> optional_object(const std::string& key);

  double number(const std::string& key);
  double number(const std::string& key, double def);
  double positive(const std::string& key);
  double positive(const std::string& key, double def);
  double nonnegative(const std::string& key, double def);
  long long integer(const std::string& key);
  long long integer(const std::string& key, long long def);
  // Integer in [lo, hi].
  long long integer_in(const std::string& key, long long def, long long lo, long long hi);
  bool boolean(const std::string& key, bool def);
  std::string string(const std::string& key);
  std::string string(const std::string& key, const std::string& def);
  // String that must be one of `allowed`.
  std::string choice(const std::string& key, const std::vector<std::string>& allowed);
  std::string choice(const std::string& key, const std::string& def,
                     const std::vector<std::string>& allowed);
  // An enumerator, by its string form (core/enum_names.hpp): one of
  // `allowed`, listed in that order (every enumerator when empty).
  template <class E, class = std::enable_if_t<std::is_enum_v<E>>>
  E choice(const std::string& key, E def, const std::vector<E>& allowed = {}) {
    return *parse_enum<E>(choice(key, std::string(enum_name(def)), enum_name_list(allowed)));
  }
  // The same or "auto" (listed first): nullopt.
  template <class E>
  std::optional<E> choice_or_auto(const std::string& key, std::optional<E> def, const std::vector<E>& allowed = {}) {
    std::vector<std::string> names = enum_name_list(allowed);
    names.insert(names.begin(), "auto");
    return parse_enum<E>(choice(key, def ? std::string(enum_name(*def)) : std::string("auto"), names));
  }

  std::vector<double> numbers(const std::string& key);
  std::vector<double> numbers(const std::string& key, const std::vector<double>& def);
  std::vector<long long> integers(const std::string& key, const std::vector<long long>& def);
  Eigen::VectorXd vector(const std::string& key, std::optional<int> size = std::nullopt);
  // Rows-of-numbers matrix; checks the shape when given.
  Eigen::MatrixXd matrix(const std::string& key, std::optional<int> rows = std::nullopt,
                         std::optional<int> cols = std::nullopt);

  // "required key is missing", with a present look-alike named as a likely typo.
  std::string missing(const std::string& key) const;
  // Records a derived value in the resolved tree without reading it.
  void record(const std::string& key, const json& value);
  // Throws on any key that was present but not read.
  void finish();

 private:
  // The key's integer value, which must lie in [lo, hi]; `range` says whether
  // the message should quote the range.
  long long integer_value(const std::string& key, long long lo, long long hi, bool range);
  // A present, unread key that looks like a typo of `key` (edit distance <= 2
  // or a case difference); empty if none.
  std::string typo_of(const std::string& key) const;

  const json& node_;
  std::string path_;
  json* resolved_;
  std::set<std::string> used_;
  // Every key the parser asked about, present or not: the vocabulary that
  // unknown-key messages suggest from.
  mutable std::set<std::string> asked_;
};

// Compact one-line rendering of a JSON value for messages (truncated).
std::string show(const json& v);

// Helpers for validating data that is not in a JSON object.
double as_number(const json& v, const std::string& path);
Eigen::MatrixXd as_matrix(const json& v, const std::string& path, std::optional<int> rows,
                          std::optional<int> cols);

// Parses a whole JSON document from text; syntax errors name the file, line
// and column. Duplicate keys in an object are errors (naming the JSON path):
// a second "paths" silently replacing the first is how a typo costs a night.
json parse_json_text(const std::string& text, const std::string& source);
json read_json_file(const std::string& path);

// Applies "key.path=value" overrides. The value is parsed as JSON when it is
// valid JSON, otherwise taken as a string. Array elements are addressed by index.
void apply_override(json& root, const std::string& assignment);

}  // namespace pirl::io
