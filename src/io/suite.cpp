#include "io/suite.hpp"

#include "core/error.hpp"
#include "io/json_reader.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pirl::io {

namespace {

std::vector<std::string> assignments(ObjectReader& r, const std::string& key) {
  std::vector<std::string> out;
  if (!r.has(key)) return out;
  const json& s = r.raw(key);
  if (!s.is_object()) throw_input(r.path_of(key), "expected an object of \"key.path\": value, got " + show(s));
  for (auto it = s.begin(); it != s.end(); ++it) out.push_back(it.key() + "=" + it.value().dump());
  return out;
}

std::vector<SuiteVariant> parse_variants(ObjectReader& e) {
  std::vector<SuiteVariant> out;
  if (!e.has("variants")) return out;
  const json& v = e.raw("variants");
  if (!v.is_array()) throw_input(e.path_of("variants"), "expected an array of {name, set}");
  for (size_t j = 0; j < v.size(); ++j) {
    const std::string vp = e.path_of("variants") + "[" + std::to_string(j) + "]";
    if (!v[j].is_object()) throw_input(vp, "expected an object {name, set}");
    ObjectReader vr(v[j], vp, nullptr);
    SuiteVariant var;
    var.name = vr.string("name");
    var.sets = assignments(vr, "set");
    vr.finish();
    out.push_back(var);
  }
  return out;
}

std::vector<std::pair<std::string, std::vector<long long>>> parse_mc(ObjectReader& e, SuiteCommand command) {
  std::vector<std::pair<std::string, std::vector<long long>>> out;
  if (!e.has("mc")) return out;
  if (command != SuiteCommand::sample_complexity) throw_input(e.path_of("mc"), "only sample_complexity experiments take \"mc\"");
  const json& m = e.raw("mc");
  if (!m.is_object()) throw_input(e.path_of("mc"), "expected {\"full\": [paths...], \"reduced\": [...]}");
  for (auto it = m.begin(); it != m.end(); ++it) {
    const std::string mp = e.path_of("mc") + "." + it.key();
    if (it.key() != "full" && it.key() != "reduced") throw_input(mp, "expected \"full\" or \"reduced\"");
    std::vector<long long> paths;
    if (!it.value().is_array() || it.value().empty()) throw_input(mp, "expected a non-empty array of path counts");
    for (const auto& n : it.value()) {
      if (!n.is_number_integer() || n.get<long long>() < 2) throw_input(mp, "path counts must be integers >= 2");
      paths.push_back(n.get<long long>());
    }
    out.emplace_back(it.key(), paths);
  }
  return out;
}

std::vector<SuiteRow> parse_rows(ObjectReader& e) {
  std::vector<SuiteRow> out;
  const json& rows = e.raw("rows");
  if (!rows.is_array()) throw_input(e.path_of("rows"), "expected an array of report rows");
  for (size_t j = 0; j < rows.size(); ++j) {
    const std::string rp = e.path_of("rows") + "[" + std::to_string(j) + "]";
    if (!rows[j].is_object()) throw_input(rp, "expected an object {name, metric, paper}");
    ObjectReader rr(rows[j], rp, nullptr);
    SuiteRow row;
    row.name = rr.string("name");
    row.metric = rr.string("metric");
    row.label = rr.string("label", "");
    row.digits = int(rr.integer_in("digits", 3, 1, 10));
    row.paper = rr.has("paper") ? rr.raw("paper") : json();
    const bool star = row.metric.find("[*]") != std::string::npos;
    if (star && row.label.empty()) throw_input(rr.path_of("label"), "a \"[*]\" metric needs a label path");
    if (!star && (row.paper.is_array() || row.paper.is_object()))
      throw_input(rr.path_of("paper"), "a list or table of numbers needs a \"[*]\" metric");
    rr.finish();
    out.push_back(row);
  }
  return out;
}

SuiteEntry parse_entry(const json& item, const std::string& p, const SuiteSpec& s) {
  if (!item.is_object()) throw_input(p, "expected an object, got " + show(item));
  ObjectReader e(item, p, nullptr);
  SuiteEntry en;
  en.id = e.string("id");
  if (en.id.empty() || en.id.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_-") != std::string::npos)
    throw_input(e.path_of("id"), "expected a folder-safe id ([a-z0-9_-]+), got " + show(json(en.id)));
  for (const auto& other : s.entries)
    if (other.id == en.id) throw_input(e.path_of("id"), "duplicate id " + show(json(en.id)));
  en.figure = e.string("figure", "");
  en.title = e.string("title", en.id);
  en.command = e.choice("command", SuiteCommand::run, {SuiteCommand::run, SuiteCommand::sample_complexity, SuiteCommand::features});
  en.config = e.string("config");
  if (!fs::exists(s.dir / en.config)) throw_input(e.path_of("config"), "no such file: " + (s.dir / en.config).string());
  en.sets = assignments(e, "set");
  en.note = e.string("note", "");
  en.variants = parse_variants(e);
  en.mc = parse_mc(e, en.command);
  en.rows = parse_rows(e);
  e.finish();
  return en;
}

}  // namespace

SuiteSpec parse_suite(const std::string& path) {
  json root = read_json_file(path);
  if (!root.is_object()) throw InputError(path + ": expected a JSON object at the top level");
  SuiteSpec s;
  s.dir = fs::path(path).parent_path();
  ObjectReader r(root, "", nullptr);
  s.title = r.string("title", "pirl suite");
  s.report = r.string("report", "REPORT.md");
  const json& ex = r.raw("experiments");
  if (!ex.is_array() || ex.empty()) throw_input("experiments", "expected a non-empty array of experiments");
  for (size_t i = 0; i < ex.size(); ++i) s.entries.push_back(parse_entry(ex[i], "experiments[" + std::to_string(i) + "]", s));
  r.finish();
  return s;
}

std::string suite_scale(const std::vector<std::string>& sets) {
  std::string scale = "full";
  for (const auto& s : sets)
    if (s.rfind("scale=", 0) == 0)
      scale = json::accept(s.substr(6)) ? json::parse(s.substr(6)).get<std::string>() : s.substr(6);
  return scale;
}

bool suite_full_scale(const std::vector<std::string>& sets) { return suite_scale(sets) == "full"; }

}  // namespace pirl::io
