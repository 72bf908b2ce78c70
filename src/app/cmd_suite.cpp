// pirl suite SUITE.json: every experiment of the paper, then REPORT.md with
// the paper's numbers beside ours.
//
// The suite file lists experiments; each names a config (relative to the
// suite file), the command that runs it ("run", which expands sweeps,
// "sample_complexity", or "features", which expands sweeps too), extra assignments, optional variants (the paper's
// way of measuring, where it differs) and the report rows: a metric path in
// the run's metrics.json and the paper's number. A path with "[*]" expands
// into one row per element (sweep points, time slices, path counts), with
// the paper's numbers given as a table keyed by each element's label (or as
// a list in the same order).
//
// Every config is validated before the first run, so a typo costs seconds.
// A run that fails is reported as failed and the suite goes on; the exit code
// is then 1.
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <set>
#include <sstream>

#include "app/commands.hpp"
#include "core/error.hpp"
#include "core/machine.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "io/json_reader.hpp"
#include "io/plot.hpp"
#include "io/run_dir.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pirl::app {

namespace {

struct Row {
  std::string name;
  std::string metric;  // dotted path into metrics.json; may hold one "[*]"
  std::string label;   // for "[*]" rows: the path of each element's label
  json paper;          // number, list (for "[*]"), string, or null
  int digits = 3;
};

struct Variant {
  std::string name;
  std::vector<std::string> sets;
};

struct Entry {
  std::string id, figure, title, command, config;
  std::vector<std::string> sets;
  std::vector<Variant> variants;
  std::vector<Row> rows;
  std::vector<std::pair<std::string, std::vector<long long>>> mc;  // sample_complexity: mode -> path counts
  std::string note;
};

struct Suite {
  std::string title;
  fs::path dir;          // folder of the suite file (configs are relative to it)
  std::string report;    // report file name, relative to dir
  std::vector<Entry> entries;
};

std::vector<std::string> assignments(io::ObjectReader& r, const std::string& key) {
  std::vector<std::string> out;
  if (!r.has(key)) return out;
  const json& s = r.raw(key);
  if (!s.is_object()) throw_input(r.path_of(key), "expected an object of \"key.path\": value, got " + io::show(s));
  for (auto it = s.begin(); it != s.end(); ++it) out.push_back(it.key() + "=" + it.value().dump());
  return out;
}

Suite parse_suite(const std::string& path) {
  json root = io::read_json_file(path);
  if (!root.is_object()) throw InputError(path + ": expected a JSON object at the top level");
  Suite s;
  s.dir = fs::path(path).parent_path();
  io::ObjectReader r(root, "", nullptr);
  s.title = r.string("title", "pirl suite");
  s.report = r.string("report", "REPORT.md");
  const json& ex = r.raw("experiments");
  if (!ex.is_array() || ex.empty()) throw_input("experiments", "expected a non-empty array of experiments");
  for (size_t i = 0; i < ex.size(); ++i) {
    const std::string p = "experiments[" + std::to_string(i) + "]";
    if (!ex[i].is_object()) throw_input(p, "expected an object, got " + io::show(ex[i]));
    io::ObjectReader e(ex[i], p, nullptr);
    Entry en;
    en.id = e.string("id");
    if (en.id.empty() || en.id.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_-") != std::string::npos)
      throw_input(e.path_of("id"), "expected a folder-safe id ([a-z0-9_-]+), got " + io::show(json(en.id)));
    for (const auto& other : s.entries)
      if (other.id == en.id) throw_input(e.path_of("id"), "duplicate id " + io::show(json(en.id)));
    en.figure = e.string("figure", "");
    en.title = e.string("title", en.id);
    en.command = e.choice("command", "run", {"run", "sample_complexity", "features"});
    en.config = e.string("config");
    if (!fs::exists(s.dir / en.config))
      throw_input(e.path_of("config"), "no such file: " + (s.dir / en.config).string());
    en.sets = assignments(e, "set");
    en.note = e.string("note", "");
    if (e.has("variants")) {
      const json& v = e.raw("variants");
      if (!v.is_array()) throw_input(e.path_of("variants"), "expected an array of {name, set}");
      for (size_t j = 0; j < v.size(); ++j) {
        const std::string vp = e.path_of("variants") + "[" + std::to_string(j) + "]";
        if (!v[j].is_object()) throw_input(vp, "expected an object {name, set}");
        io::ObjectReader vr(v[j], vp, nullptr);
        Variant var;
        var.name = vr.string("name");
        var.sets = assignments(vr, "set");
        vr.finish();
        en.variants.push_back(var);
      }
    }
    if (e.has("mc")) {
      if (en.command != "sample_complexity")
        throw_input(e.path_of("mc"), "only sample_complexity experiments take \"mc\"");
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
        en.mc.emplace_back(it.key(), paths);
      }
    }
    const json& rows = e.raw("rows");
    if (!rows.is_array()) throw_input(e.path_of("rows"), "expected an array of report rows");
    for (size_t j = 0; j < rows.size(); ++j) {
      const std::string rp = e.path_of("rows") + "[" + std::to_string(j) + "]";
      if (!rows[j].is_object()) throw_input(rp, "expected an object {name, metric, paper}");
      io::ObjectReader rr(rows[j], rp, nullptr);
      Row row;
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
      en.rows.push_back(row);
    }
    e.finish();
    s.entries.push_back(en);
  }
  r.finish();
  return s;
}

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

struct Outcome {
  json metrics;           // of the main run
  std::vector<json> variants;
  std::string error;      // non-empty: the run failed
  bool reused = false;    // from an earlier suite run (not selected by --only)
  double wall_s = 0;
  fs::path dir;
};

CommandArgs child_args(const CommandArgs& a, const std::string& command, const fs::path& config, const fs::path& out,
                       const std::vector<std::string>& sets) {
  CommandArgs c = a;
  c.command = command;
  c.config_path = config.string();
  c.out = out;
  c.out_given = true;
  c.parsed = nullptr;
  c.sets = a.sets;
  c.sets.insert(c.sets.end(), sets.begin(), sets.end());
  return c;
}

json read_metrics(const fs::path& dir) { return io::read_json_file((dir / "metrics.json").string()); }

// MC without and with reduction (simulate --sample-complexity), and the PINN
// trained on reduced MC data at each path count (the config's sweep); one
// plot with the three curves.
json run_sample_complexity_entry(const CommandArgs& a, const Entry& e, const fs::path& config, const fs::path& out,
                                 bool full_scale) {
  json m = json::object();
  io::PlotSpec spec;
  spec.title = e.title;
  spec.xlabel = "number of samples (paths per start point)";
  spec.ylabel = "mean % error at the test slice";
  spec.logx = spec.logy = true;
  for (const auto& [mode, paths] : e.mc) {
    std::vector<std::string> sets = e.sets;
    sets.push_back("simulate.sample_complexity.modes=[\"" + mode + "\"]");
    if (full_scale) sets.push_back("simulate.sample_complexity.paths=" + json(paths).dump());
    run_sample_complexity(child_args(a, "simulate", config, out / ("mc_" + mode), sets));
    json r = read_metrics(out / ("mc_" + mode));
    json curve = json::array();
    io::Series s{mode == "full" ? "MC without reduction" : "MC with reduction", {}, {}, {}, "linespoints pt 7 lw 2"};
    for (const auto& row : r["results"]) {
      curve.push_back({{"n_paths", row["n_paths"]}, {"pct_err", row["pct_err"]}, {"abs_err", row["abs_err"]},
                       {"wall_s", row["wall_s"]}});
      s.x.push_back(row["n_paths"].get<double>());
      s.y.push_back(row["pct_err"].get<double>());
    }
    m[mode] = curve;
    spec.series.push_back(s);
  }
  run_pipeline(child_args(a, "run", config, out / "pinn", e.sets));
  json p = read_metrics(out / "pinn");
  json curve = json::array();
  io::Series s{"PINN with reduction", {}, {}, {}, "linespoints pt 5 lw 2"};
  for (const auto& pt : p["points"]) {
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
  if (io::render_png(spec, out / "sample_complexity.png", &why)) plots.push_back("sample_complexity.png");
  m["plots"] = plots;
  io::RunDir(out).write_json("metrics.json", m);
  return m;
}

// "run" (the pipeline, which expands sweeps) or "features" (feature
// learning, which does too).
void run_command(const std::string& command, const CommandArgs& c) {
  if (command == "features")
    run_features(c);
  else
    run_pipeline(c);
}

std::vector<std::string> plots_of(const json& metrics) {
  std::vector<std::string> out;
  if (metrics.contains("plots"))
    for (const auto& p : metrics["plots"]) out.push_back(p.get<std::string>());
  return out;
}

}  // namespace

void add_suite_options(cxxopts::Options& o) {
  o.add_options()("only", "run only these experiment ids (comma-separated)", cxxopts::value<std::string>())(
      "report", "write the report here (default: the suite's \"report\" beside the suite file at full scale, "
                "else OUT/REPORT.md)",
      cxxopts::value<std::string>())(
      "report-only", "run nothing: rebuild the report from the earlier runs in the output folder");
}

int run_suite(const CommandArgs& a) {
  Stopwatch total;
  Suite suite = parse_suite(a.config_path);
  std::string scale = "full";
  for (const auto& s : a.sets)
    if (s.rfind("scale=", 0) == 0) scale = json::accept(s.substr(6)) ? json::parse(s.substr(6)).get<std::string>() : s.substr(6);
  const bool full_scale = scale == "full";
  std::set<std::string> only;
  if (a.parsed && a.parsed->count("only")) {
    std::stringstream ss((*a.parsed)["only"].as<std::string>());
    std::string id;
    while (std::getline(ss, id, ',')) {
      bool found = false;
      for (const auto& e : suite.entries) found |= e.id == id;
      if (!found) throw_input("--only", "no experiment with id " + io::show(json(id)));
      only.insert(id);
    }
  }
  const fs::path out = a.out_given ? a.out : fs::path("runs") / "suite";
  fs::path report = full_scale ? suite.dir / suite.report : out / "REPORT.md";
  if (a.parsed && a.parsed->count("report")) report = (*a.parsed)["report"].as<std::string>();

  // Validate every config (with its sets and variants) before running anything.
  std::vector<const Entry*> todo;
  const bool report_only = a.parsed && a.parsed->count("report-only");
  for (const auto& e : suite.entries) {
    if (report_only || (!only.empty() && !only.count(e.id))) continue;
    const fs::path cfg = suite.dir / e.config;
    std::vector<std::string> sets = a.sets;
    sets.insert(sets.end(), e.sets.begin(), e.sets.end());
    try {
      io::load_experiment(cfg.string(), sets);
      for (const auto& v : e.variants) {
        auto vs = sets;
        vs.insert(vs.end(), v.sets.begin(), v.sets.end());
        io::load_experiment(cfg.string(), vs);
      }
    } catch (const InputError& err) {
      throw InputError("suite experiment " + e.id + " (" + cfg.string() + "): " + err.what());
    }
    todo.push_back(&e);
  }
  std::cerr << "suite: " << todo.size() << " experiments, scale " << scale << ", output " << out.string() << "\n";

  std::vector<Outcome> outcomes;
  int failed = 0;
  for (size_t i = 0; i < todo.size(); ++i) {
    const Entry& e = *todo[i];
    std::cerr << "\n##### [suite " << i + 1 << "/" << todo.size() << "] " << e.id << ": " << e.title << " (elapsed "
              << format_duration(total.seconds()) << ")\n";
    Outcome o;
    o.dir = out / e.id;
    Stopwatch clock;
    const fs::path cfg = suite.dir / e.config;
    // Variants rerun the entry's command; those of sample_complexity, the pipeline.
    const std::string variant_command = e.command == "features" ? "features" : "run";
    try {
      if (e.command == "sample_complexity") {
        o.metrics = run_sample_complexity_entry(a, e, cfg, o.dir, full_scale);
      } else {
        run_command(e.command, child_args(a, e.command, cfg, o.dir, e.sets));
        o.metrics = read_metrics(o.dir);
      }
      for (size_t j = 0; j < e.variants.size(); ++j) {
        auto sets = e.sets;
        sets.insert(sets.end(), e.variants[j].sets.begin(), e.variants[j].sets.end());
        const fs::path vdir = o.dir / ("variant_" + std::to_string(j + 1));
        run_command(variant_command, child_args(a, variant_command, cfg, vdir, sets));
        o.variants.push_back(read_metrics(vdir));
      }
    } catch (const std::exception& err) {
      o.error = err.what();
      ++failed;
      std::cerr << "suite: " << e.id << " FAILED: " << o.error << "\n";
    }
    o.wall_s = clock.seconds();
    if (o.error.empty()) io::RunDir(o.dir).write_json("suite_entry.json", {{"id", e.id}, {"wall_s", o.wall_s}});
    outcomes.push_back(std::move(o));
  }

  // With --only, the report still covers the other experiments, from their
  // earlier runs in the same output folder where those exist.
  std::vector<const Entry*> shown;
  std::vector<Outcome> shown_outcomes;
  for (const auto& e : suite.entries) {
    bool ran = false;
    for (size_t i = 0; i < todo.size(); ++i)
      if (todo[i] == &e) {
        shown.push_back(&e);
        shown_outcomes.push_back(outcomes[i]);
        ran = true;
      }
    if (ran) continue;
    const fs::path dir = out / e.id;
    if (!fs::exists(dir / "metrics.json")) continue;
    try {
      Outcome o;
      o.dir = dir;
      o.reused = true;
      o.metrics = read_metrics(dir);
      o.wall_s = -1;
      if (fs::exists(dir / "suite_entry.json")) {
        o.wall_s = io::read_json_file((dir / "suite_entry.json").string())["wall_s"].get<double>();
      } else if (fs::exists(out / "metrics.json")) {  // written by the earlier suite run
        const json earlier = read_metrics(out);
        for (const auto& x : earlier["experiments"])
          if (x["id"] == e.id && x["ok"].get<bool>()) o.wall_s = x["wall_s"].get<double>();
      }
      if (o.wall_s < 0) continue;
      for (size_t j = 0; j < e.variants.size(); ++j)
        o.variants.push_back(read_metrics(dir / ("variant_" + std::to_string(j + 1))));
      shown.push_back(&e);
      shown_outcomes.push_back(std::move(o));
    } catch (const std::exception&) {
      // an incomplete earlier run: leave it out of the report
    }
  }

  // The report, with every image copied beside it (REPORT.md is committed;
  // run directories are not).
  const fs::path report_dir = report.parent_path().empty() ? fs::path(".") : report.parent_path();
  const fs::path assets = report_dir / "report";
  double shown_wall = 0;
  for (const auto& o : shown_outcomes) shown_wall += o.wall_s;
  std::ostringstream r;
  r << "# " << suite.title << "\n\n"
    << "Generated by `pirl suite " << a.config_path << "` on " << today_utc() << ", " << cpu_model_name() << " ("
    << a.threads << " thread(s) for sampling, 1 for training), seed " << a.seed << ", scale `" << scale
    << "`. Wall time of the experiments shown: " << format_duration(shown_wall) << " (this invocation: "
    << format_duration(total.seconds()) << ").\n\n"
    << "\"Ours\" is measured against the exact reference (Riccati or finite differences), never against the paper's "
       "own ground truth (see NOTES.md). Percentage error = mean |pred - truth| / |truth| x 100 over the test slice; "
       "absolute error = mean |pred - truth|.\n\n"
    << "| experiment | figure | status | wall time |\n|---|---|---|---|\n";
  for (size_t i = 0; i < shown.size(); ++i)
    r << "| [" << shown[i]->id << "](#" << shown[i]->id << ") | " << shown[i]->figure << " | "
      << (!shown_outcomes[i].error.empty() ? "FAILED" : shown_outcomes[i].reused ? "ok (earlier run)" : "ok") << " | " << format_duration(shown_outcomes[i].wall_s) << " |\n";
  for (size_t i = 0; i < shown.size(); ++i) {
    const Entry& e = *shown[i];
    const Outcome& o = shown_outcomes[i];
    r << "\n<a id=\"" << e.id << "\"></a>\n## " << e.figure << (e.figure.empty() ? "" : ": ") << e.title << "\n\n";
    if (e.command != "sample_complexity") {
      r << "`pirl " << e.command << " " << (suite.dir / e.config).string();
      for (const auto& s : e.sets) r << " --set " << plain_assignment(s);
      r << "`";
    } else {
      r << "`pirl suite " << a.config_path << " --only " << e.id << "` (config " << (suite.dir / e.config).string()
        << ")";
    }
    r << ", " << format_duration(o.wall_s) << ".\n\n";
    if (!e.note.empty()) r << e.note << "\n\n";
    if (!o.error.empty()) {
      r << "**Failed:** " << o.error << "\n";
      continue;
    }
    r << "| quantity | paper | ours |";
    for (const auto& v : e.variants) r << " ours, " << v.name << " |";
    r << "\n|---|---|---|";
    for (size_t j = 0; j < e.variants.size(); ++j) r << "---|";
    r << "\n";
    for (const auto& row : e.rows) {
      auto vals = lookup(o.metrics, row.metric);
      if (row.metric.find("[*]") == std::string::npos) {
        r << "| " << row.name << " | " << cell(row.paper, row.digits) << " | " << cell(vals.front(), row.digits)
          << " |";
        for (const auto& v : o.variants) r << " " << cell(lookup(v, row.metric).front(), row.digits) << " |";
        r << "\n";
        continue;
      }
      auto labels = lookup(o.metrics, row.label);
      std::vector<std::vector<json>> vvals;
      for (const auto& v : o.variants) vvals.push_back(lookup(v, row.metric));
      for (size_t k = 0; k < vals.size(); ++k) {
        const std::string label = k < labels.size() ? cell(labels[k], 4) : "?";
        json paper = row.paper;
        if (row.paper.is_array()) paper = k < row.paper.size() ? row.paper[k] : json();
        if (row.paper.is_object()) paper = row.paper.contains(label) ? row.paper[label] : json();
        r << "| " << row.name << " (" << label << ") | "
          << cell(paper, row.digits) << " | " << cell(vals[k], row.digits) << " |";
        for (const auto& vv : vvals) r << " " << (k < vv.size() ? cell(vv[k], row.digits) : "-") << " |";
        r << "\n";
      }
    }
    r << "\n";
    std::vector<std::pair<fs::path, std::string>> images;
    for (const auto& p : plots_of(o.metrics)) images.emplace_back(o.dir / p, p);
    for (size_t j = 0; j < o.variants.size(); ++j)
      for (const auto& p : plots_of(o.variants[j]))
        images.emplace_back(o.dir / ("variant_" + std::to_string(j + 1)) / p, e.variants[j].name + ": " + p);
    for (const auto& [src, caption] : images) {
      if (!fs::exists(src)) continue;
      fs::create_directories(assets / e.id);
      std::string name = io::slug_of(caption);
      fs::copy_file(src, assets / e.id / name, fs::copy_options::overwrite_existing);
      r << "![" << caption << "](report/" << e.id << "/" << name << ")\n";
    }
  }
  io::RunDir(report_dir).write_text(report.filename().string(), r.str());
  json m = {{"scale", scale},
            {"wall_s", total.seconds()},
            {"experiments_wall_s", shown_wall},
            {"report", report.string()},
            {"experiments", json::array()}};
  for (size_t i = 0; i < shown.size(); ++i)
    m["experiments"].push_back({{"id", shown[i]->id},
                                {"ok", shown_outcomes[i].error.empty()},
                                {"reused", shown_outcomes[i].reused},
                                {"error", shown_outcomes[i].error},
                                {"wall_s", shown_outcomes[i].wall_s},
                                {"dir", shown_outcomes[i].dir.string()}});
  io::RunDir(out).write_json("metrics.json", m);
  std::cout << "suite: " << todo.size() - size_t(failed) << "/" << todo.size() << " experiments ok, "
            << format_duration(total.seconds()) << "\nwrote " << report.string() << " and " << out.string() << "/\n";
  if (failed) throw RuntimeFailure(std::to_string(failed) + " experiment(s) failed (see the report)");
  return 0;
}

}  // namespace pirl::app
