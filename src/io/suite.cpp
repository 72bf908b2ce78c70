#include "io/suite.hpp"

#include <cctype>
#include <cstdio>
#include <memory>
#include <thread>

#include "core/error.hpp"
#include "core/machine.hpp"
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

std::vector<uint64_t> parse_seeds(ObjectReader& e) {
  std::vector<uint64_t> out;
  if (!e.has("seeds")) return out;
  const json& v = e.raw("seeds");
  if (!v.is_array() || v.empty()) throw_input(e.path_of("seeds"), "expected a non-empty array of seeds, got " + show(v));
  for (const auto& s : v) {
    if (!s.is_number_unsigned() || s.get<uint64_t>() == 0)
      throw_input(e.path_of("seeds"), "seeds must be integers >= 1, got " + show(s));
    for (uint64_t o : out)
      if (o == s.get<uint64_t>()) throw_input(e.path_of("seeds"), "duplicate seed " + show(s));
    out.push_back(s.get<uint64_t>());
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
  en.seeds = parse_seeds(e);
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

namespace {

// The command's standard output, trailing whitespace removed; "" on failure.
std::string command_output(const std::string& cmd) {
  std::unique_ptr<FILE, int (*)(FILE*)> p(popen(cmd.c_str(), "r"), pclose);
  if (!p) return "";
  std::string out;
  char buf[256];
  while (size_t n = std::fread(buf, 1, sizeof buf, p.get())) out.append(buf, n);
  while (!out.empty() && std::isspace(static_cast<unsigned char>(out.back()))) out.pop_back();
  return out;
}

std::string quoted(const fs::path& p) {
  std::string q = "'";
  for (char c : p.string()) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

}  // namespace

std::string source_commit(const fs::path& dir) {
  const std::string git = "git -C " + quoted(dir.empty() ? fs::path(".") : dir);
  const std::string sha = command_output(git + " rev-parse --short=12 HEAD 2>/dev/null");
  if (sha.empty()) return "unknown";
  const bool changed = !command_output(git + " status --porcelain --untracked-files=no 2>/dev/null").empty();
  return changed ? sha + "+changes" : sha;
}

std::string machine_description() {
  // The test models/jet.cpp makes when it picks its kernels.
#if defined(__x86_64__) && defined(__GNUC__)
  const bool avx512 = __builtin_cpu_supports("avx512f");
#else
  const bool avx512 = false;
#endif
  return cpu_model_name() + ", " + std::to_string(std::thread::hardware_concurrency()) + " cores, " +
         (avx512 ? "AVX-512" : "no AVX-512");
}

fs::path seed_dir(const fs::path& entry_dir, uint64_t seed) { return entry_dir / ("seed_" + std::to_string(seed)); }

std::string suite_scale(const std::vector<std::string>& sets) {
  std::string scale = "full";
  for (const auto& s : sets)
    if (s.rfind("scale=", 0) == 0)
      scale = json::accept(s.substr(6)) ? json::parse(s.substr(6)).get<std::string>() : s.substr(6);
  return scale;
}

bool suite_full_scale(const std::vector<std::string>& sets) { return suite_scale(sets) == "full"; }

}  // namespace pirl::io
