#include "io/suite_report.hpp"

#include <algorithm>
#include <iomanip>
#include <sstream>

#include "core/machine.hpp"
#include "core/progress.hpp"
#include "io/plot.hpp"
#include "io/run_dir.hpp"
#include "io/variants.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pirl::io {

namespace {

// Looks up a dotted path ("a.b[*].c" expands the array at b). Missing -> null.
std::vector<json> lookup(const json& root, const std::string& path) {
  std::vector<json> cur = {root};
  std::stringstream ss(path);
  std::string part;
  while (std::getline(ss, part, '.')) {
    bool star = part.size() > 3 && part.compare(part.size() - 3, 3, "[*]") == 0;
    if (star) part = part.substr(0, part.size() - 3);
    std::vector<json> next;
    for (const auto& n : cur) {
      json v = n.is_object() && n.contains(part) ? n[part] : json();
      if (star) {
        if (v.is_array())
          for (const auto& e : v) next.push_back(e);
      } else {
        next.push_back(v);
      }
    }
    cur = std::move(next);
  }
  return cur;
}

std::string cell(const json& v, int digits) {
  if (v.is_null()) return "-";
  if (v.is_string()) return v.get<std::string>();
  if (v.is_number()) {
    std::ostringstream s;
    s << std::setprecision(digits) << v.get<double>();
    return s.str();
  }
  return v.dump();
}

// "key=\"text\"" -> "key=text" (--set takes a bare string); JSON otherwise.
std::string plain_assignment(const std::string& s) {
  auto eq = s.find('=');
  json v = json::parse(s.substr(eq + 1));
  return s.substr(0, eq + 1) + (v.is_string() ? v.get<std::string>() : v.dump());
}

std::vector<std::string> plots_of(const json& metrics) {
  std::vector<std::string> out;
  if (metrics.contains("plots"))
    for (const auto& p : metrics["plots"]) out.push_back(p.get<std::string>());
  return out;
}

double shown_wall_s(const SuiteSummary& s) {
  double wall = 0;
  for (const auto& o : s.shown) wall += o.wall_s;
  return wall;
}

// The distinct non-empty values of one field over the outcomes, joined.
template <class F>
std::string distinct(const SuiteSummary& s, F field) {
  std::vector<std::string> seen;
  for (const auto& o : s.shown) {
    const std::string v = field(o);
    if (!v.empty() && std::find(seen.begin(), seen.end(), v) == seen.end()) seen.push_back(v);
  }
  std::string out;
  for (const auto& v : seen) out += (out.empty() ? "" : " and ") + v;
  return out.empty() ? "unknown" : out;
}

// Three lines: the title, then the command, the commit, the machine and the
// total wall time (the experiments' own, summed, when some were run by
// earlier invocations into the same folder).
void write_header(std::ostream& r, const SuiteSpec& suite, const SuiteSummary& s, const SuiteReportInfo& info) {
  size_t reused = 0;
  for (const auto& o : s.shown) reused += o.reused;
  r << "# " << suite.title << "\n\n"
    << "`pirl suite " << info.suite_path << " --seed " << info.seed << " --threads " << info.threads
    << (s.scale == "full" ? "" : " --set scale=" + s.scale) << "` at commit "
    << distinct(s, [](const SuiteOutcome& o) { return o.commit; }) << ", on "
    << distinct(s, [](const SuiteOutcome& o) { return o.machine; }) << " (" << info.threads
    << " thread(s) for sampling, 1 for training); total wall time " << format_duration(shown_wall_s(s))
    << (reused ? ", summed over the experiments, " + std::to_string(reused) + " of which ran in earlier invocations "
                 "into the same folder (--only), gathered on " + today_utc()
               : ", " + today_utc())
    << ".\n\n";
}

// The table of contents, and how to read the tables.
void write_contents(std::ostream& r, const SuiteSummary& s) {
  r << "| experiment | figure | status | wall time |\n|---|---|---|---|\n";
  for (const auto& o : s.shown)
    r << "| [" << o.entry->id << "](#" << o.entry->id << ") | " << o.entry->figure << " | "
      << (!o.error.empty() ? "FAILED" : "ok") << " | " << format_duration(o.wall_s) << " |\n";
  r << "\n\"Ours\" is measured against the exact reference (Riccati or finite differences), never against the "
       "paper's own ground truth (see NOTES.md). Percentage error = mean |pred - truth| / |truth| x 100 over the "
       "test slice; absolute error = mean |pred - truth|. An experiment run at several seeds shows the median over "
       "them and, in brackets, the smallest and largest value.\n";
}

// One seeded cell: the median of the numbers and their range; a string when
// every seed gave the same one.
std::string seeds_cell(const std::vector<json>& vals, int digits) {
  std::vector<double> x;
  for (const auto& v : vals)
    if (v.is_number()) x.push_back(v.get<double>());
  if (x.size() != vals.size()) {
    for (const auto& v : vals)
      if (v != vals.front()) return "varies";
    return cell(vals.front(), digits);
  }
  std::sort(x.begin(), x.end());
  const size_t n = x.size();
  const double median = n % 2 ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2]);
  return cell(median, digits) + " [" + cell(x.front(), digits) + ", " + cell(x.back(), digits) + "]";
}

// Ours: one run's value, or the seeds' median and range, of element k of
// a row's metric (k = 0 for a plain metric).
std::string ours_cell(const SuiteOutcome& o, const SuiteRow& row, size_t k) {
  if (o.seed_metrics.empty()) {
    const auto vals = lookup(o.metrics, row.metric);
    return k < vals.size() ? cell(vals[k], row.digits) : "-";
  }
  std::vector<json> per_seed;
  for (const auto& m : o.seed_metrics) {
    const auto vals = lookup(m, row.metric);
    if (k >= vals.size()) return "-";
    per_seed.push_back(vals[k]);
  }
  return seeds_cell(per_seed, row.digits);
}

// The rows of one experiment's table: the paper's number, ours, and ours
// under each variant.
void write_rows(std::ostream& r, const SuiteEntry& e, const SuiteOutcome& o) {
  r << "| quantity | paper | ours" << (o.seed_metrics.empty() ? "" : ", median [range] of " +
                                                                        std::to_string(o.seed_metrics.size()) + " seeds")
    << " |";
  for (const auto& v : e.variants) r << " ours, " << v.name << (o.seed_metrics.empty() ? "" : " (first seed)") << " |";
  r << "\n|---|---|---|";
  for (size_t j = 0; j < e.variants.size(); ++j) r << "---|";
  r << "\n";
  for (const auto& row : e.rows) {
    if (row.metric.find("[*]") == std::string::npos) {
      r << "| " << row.name << " | " << cell(row.paper, row.digits) << " | " << ours_cell(o, row, 0) << " |";
      for (const auto& v : o.variants) r << " " << cell(lookup(v, row.metric).front(), row.digits) << " |";
      r << "\n";
      continue;
    }
    const auto vals = lookup(o.metrics, row.metric);
    const auto labels = lookup(o.metrics, row.label);
    std::vector<std::vector<json>> vvals;
    for (const auto& v : o.variants) vvals.push_back(lookup(v, row.metric));
    for (size_t k = 0; k < vals.size(); ++k) {
      const std::string label = k < labels.size() ? cell(labels[k], 4) : "?";
      json paper = row.paper;
      if (row.paper.is_array()) paper = k < row.paper.size() ? row.paper[k] : json();
      if (row.paper.is_object()) paper = row.paper.contains(label) ? row.paper[label] : json();
      r << "| " << row.name << " (" << label << ") | " << cell(paper, row.digits) << " | " << ours_cell(o, row, k)
        << " |";
      for (const auto& vv : vvals) r << " " << (k < vv.size() ? cell(vv[k], row.digits) : "-") << " |";
      r << "\n";
    }
  }
  r << "\n";
}

// Copies the experiment's plots (and its variants') into assets/<id>/ and links them.
void write_images(std::ostream& r, const SuiteEntry& e, const SuiteOutcome& o, const fs::path& assets) {
  std::vector<std::pair<fs::path, std::string>> images;
  const fs::path main_dir = e.seeds.empty() ? o.dir : seed_dir(o.dir, e.seeds.front());
  for (const auto& p : plots_of(o.metrics))
    images.emplace_back(main_dir / p, e.seeds.empty() ? p : "seed " + std::to_string(e.seeds.front()) + ": " + p);
  for (size_t j = 0; j < o.variants.size(); ++j)
    for (const auto& p : plots_of(o.variants[j]))
      images.emplace_back(o.dir / ("variant_" + std::to_string(j + 1)) / p, e.variants[j].name + ": " + p);
  for (const auto& [src, caption] : images) {
    if (!fs::exists(src)) continue;
    fs::create_directories(assets / e.id);
    std::string name = slug_of(caption);
    fs::copy_file(src, assets / e.id / name, fs::copy_options::overwrite_existing);
    r << "![" << caption << "](report/" << e.id << "/" << name << ")\n";
  }
}

std::string seed_list(const std::vector<uint64_t>& seeds) {
  std::string out;
  for (uint64_t s : seeds) out += (out.empty() ? "" : ", ") + std::to_string(s);
  return out;
}

void write_section(std::ostream& r, const SuiteSpec& suite, const SuiteOutcome& o, const SuiteReportInfo& info,
                   const fs::path& assets) {
  const SuiteEntry& e = *o.entry;
  r << "\n<a id=\"" << e.id << "\"></a>\n## " << e.figure << (e.figure.empty() ? "" : ": ") << e.title << "\n\n";
  if (e.command != SuiteCommand::sample_complexity) {
    r << "`pirl " << enum_name(e.command) << " " << (suite.dir / e.config).string();
    for (const auto& s : e.sets) r << " --set " << plain_assignment(s);
    r << (e.seeds.empty() ? "`" : " --seed S` for S = " + seed_list(e.seeds));
  } else {
    r << "`pirl suite " << info.suite_path << " --only " << e.id << "` (config " << (suite.dir / e.config).string()
      << (e.seeds.empty() ? "" : ", seeds " + seed_list(e.seeds)) << ")";
  }
  r << ", " << format_duration(o.wall_s) << ".\n\n";
  if (!e.note.empty()) r << e.note << "\n\n";
  if (!o.error.empty()) {
    r << "**Failed:** " << o.error << "\n";
    return;
  }
  write_rows(r, e, o);
  write_images(r, e, o, assets);
}

}  // namespace

json write_sample_complexity_entry(const fs::path& out, const std::string& title,
                                   const std::vector<std::pair<std::string, json>>& mc, const json& pinn) {
  json m = json::object();
  PlotSpec spec;
  spec.title = title;
  spec.xlabel = "number of samples (paths per start point)";
  spec.ylabel = "mean % error at the test slice";
  spec.logx = spec.logy = true;
  for (const auto& [mode, r] : mc) {
    json curve = json::array();
    Series s{mode == "full" ? "MC without reduction" : "MC with reduction", {}, {}, {}, "linespoints pt 7 lw 2"};
    for (const auto& row : r["results"]) {
      curve.push_back({{"n_paths", row["n_paths"]}, {"pct_err", row["pct_err"]}, {"abs_err", row["abs_err"]},
                       {"wall_s", row["wall_s"]}});
      s.x.push_back(row["n_paths"].get<double>());
      s.y.push_back(row["pct_err"].get<double>());
    }
    m[mode] = curve;
    spec.series.push_back(s);
  }
  json curve = json::array();
  Series s{"PINN with reduction", {}, {}, {}, "linespoints pt 5 lw 2"};
  for (const auto& pt : pinn["points"]) {
    double n = 0;
    for (auto it = pt["values"].begin(); it != pt["values"].end(); ++it)
      if (it.key() == "simulate.paths") n = it.value().get<double>();
    curve.push_back({{"n_paths", n}, {"pct_err", pt["test"]["pct_err"]}, {"abs_err", pt["test"]["abs_err"]},
                     {"train_s", pt["train_s"]}});
    s.x.push_back(n);
    s.y.push_back(pt["test"]["pct_err"].get<double>());
  }
  m["pinn"] = curve;
  spec.series.push_back(s);
  std::string why;
  json plots = json::array();
  if (render_png(spec, out / "sample_complexity.png", &why)) plots.push_back("sample_complexity.png");
  m["plots"] = plots;
  RunDir(out).write_json("metrics.json", m);
  return m;
}

void write_suite_report(const SuiteSpec& suite, const SuiteSummary& s, const fs::path& report,
                        const SuiteReportInfo& info) {
  const fs::path report_dir = report.parent_path().empty() ? fs::path(".") : report.parent_path();
  const fs::path assets = report_dir / "report";
  std::ostringstream r;
  write_header(r, suite, s, info);
  write_contents(r, s);
  for (const auto& o : s.shown) write_section(r, suite, o, info, assets);
  RunDir(report_dir).write_text(report.filename().string(), r.str());
  json m = {{"scale", s.scale},
            {"wall_s", info.invocation->seconds()},
            {"experiments_wall_s", shown_wall_s(s)},
            {"report", report.string()},
            {"experiments", json::array()}};
  for (const auto& o : s.shown)
    m["experiments"].push_back({{"id", o.entry->id},
                                {"ok", o.error.empty()},
                                {"reused", o.reused},
                                {"error", o.error},
                                {"wall_s", o.wall_s},
                                {"seeds", o.entry->seeds},
                                {"commit", o.commit},
                                {"dir", o.dir.string()}});
  RunDir(s.out).write_json("metrics.json", m);
}

}  // namespace pirl::io
