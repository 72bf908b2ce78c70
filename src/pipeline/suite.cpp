#include "pipeline/suite.hpp"

#include "pipeline/features.hpp"

#include "core/error.hpp"
#include "core/progress.hpp"
#include "core/timer.hpp"
#include "io/json_reader.hpp"
#include "io/preflight.hpp"
#include "io/simulate_report.hpp"
#include "io/suite_report.hpp"
#include "pipeline/simulate.hpp"
#include "pipeline/stages.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pirl::pipeline {

namespace {

json read_metrics(const fs::path& dir) { return io::read_json_file((dir / "metrics.json").string()); }

std::vector<std::string> concat(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// Every selected config, with its sets and variants, loads and validates.
std::vector<const io::SuiteEntry*> validate(const io::SuiteSpec& suite, const SuiteOptions& opt) {
  std::vector<const io::SuiteEntry*> todo;
  for (const auto& e : suite.entries) {
    if (opt.report_only || (!opt.only.empty() && !opt.only.count(e.id))) continue;
    const fs::path cfg = suite.dir / e.config;
    const std::vector<std::string> sets = concat(opt.sets, e.sets);
    try {
      io::load_experiment(cfg.string(), sets);
      for (const auto& v : e.variants) io::load_experiment(cfg.string(), concat(sets, v.sets));
    } catch (const InputError& err) {
      throw InputError("suite experiment " + e.id + " (" + cfg.string() + "): " + err.what());
    }
    todo.push_back(&e);
  }
  return todo;
}

// The command a run or features entry's children run (a sample_complexity
// entry's PINN sweep and variants: the pipeline).
ChildCommand child_command(const io::SuiteEntry& e) {
  return e.command == io::SuiteCommand::features ? ChildCommand::features : ChildCommand::run;
}

class SuiteRunner {
 public:
  SuiteRunner(const io::SuiteSpec& suite, const RunContext& ctx, const SuiteOptions& opt, bool full_scale)
      : suite_(suite), ctx_(ctx), opt_(opt), full_scale_(full_scale), commit_(io::source_commit(suite.dir)),
        machine_(io::machine_description()) {}

  io::SuiteOutcome run_entry(const io::SuiteEntry& e) const {
    io::SuiteOutcome o;
    o.entry = &e;
    o.dir = opt_.out / e.id;
    o.commit = commit_;
    o.machine = machine_;
    Stopwatch clock;
    const fs::path cfg = suite_.dir / e.config;
    const std::vector<std::string> sets = concat(opt_.sets, e.sets);
    // Variants rerun the entry's command; those of sample_complexity, the pipeline.
    const ChildCommand variant_command = child_command(e);
    const uint64_t first_seed = e.seeds.empty() ? ctx_.seed : e.seeds.front();
    try {
      if (e.seeds.empty()) {
        o.metrics = run_main(e, cfg, o.dir, ctx_.seed);
      } else {
        for (const uint64_t seed : e.seeds) {
          *opt_.log << "suite: " << e.id << ", seed " << seed << "\n";
          o.seed_metrics.push_back(run_main(e, cfg, io::seed_dir(o.dir, seed), seed));
        }
        o.metrics = o.seed_metrics.front();
      }
      for (size_t j = 0; j < e.variants.size(); ++j) {
        const fs::path vdir = o.dir / ("variant_" + std::to_string(j + 1));
        run_child({variant_command, cfg, concat(sets, e.variants[j].sets), vdir, first_seed});
        o.variants.push_back(read_metrics(vdir));
      }
    } catch (const std::exception& err) {
      o.error = err.what();
      *opt_.log << "suite: " << e.id << " FAILED: " << o.error << "\n";
    }
    o.wall_s = clock.seconds();
    if (o.error.empty())
      io::RunDir(o.dir).write_json("suite_entry.json", {{"id", e.id},
                                                        {"wall_s", o.wall_s},
                                                        {"seeds", e.seeds},
                                                        {"commit", o.commit},
                                                        {"machine", o.machine}});
    return o;
  }

 private:
  io::Experiment load(const SuiteChild& c) const {
    io::Experiment ex = io::load_experiment(c.config.string(), c.sets);
    io::use_device(ex, opt_.device);
    return ex;
  }

  void check_resources(const SuiteChild& c, const io::ExperimentConfig& cfg) const {
    io::ResourceOptions ro;
    ro.command = enum_name(c.command);
    ro.threads = ctx_.threads;
    io::check_resources_or_throw(cfg, ro, opt_.force, opt_.quiet, *ctx_.log);
  }

  // The child's experiment, every run of which must fit: all are checked
  // before the first starts.
  io::Experiment load_checked(const SuiteChild& c) const {
    io::Experiment ex = load(c);
    if (ex.is_sweep())
      for (const auto& p : ex.points) check_resources(c, p.config);
    else
      check_resources(c, ex.base);
    return ex;
  }

  // The entry's command at one seed, into `dir`; its metrics.
  json run_main(const io::SuiteEntry& e, const fs::path& cfg, const fs::path& dir, uint64_t seed) const {
    if (e.command == io::SuiteCommand::sample_complexity) return run_sample_complexity_entry(e, cfg, dir, seed);
    run_child({child_command(e), cfg, concat(opt_.sets, e.sets), dir, seed});
    return read_metrics(dir);
  }

  RunContext child_context(const SuiteChild& c, const std::string& device) const {
    RunContext ctx = ctx_;
    ctx.device = device;
    ctx.seed = c.seed;
    return ctx;
  }

  void run_child(const SuiteChild& c) const {
    if (c.command == ChildCommand::features) return learn(c);
    const io::Experiment ex = load_checked(c);
    const io::RunDir dir(c.out);
    const RunContext ctx = child_context(c, ex.base.device);
    RunOptions ro;
    if (opt_.run_options) {
      ro = opt_.run_options(c, dir);
    } else {
      ro.dir = &dir;
      ro.command = enum_name(c.command);
    }
    const json m = run(ex, ctx, ro);
    if (opt_.run_done) opt_.run_done(c, ex, m, dir);
  }

  // Feature learning (pipeline/features.hpp), of one config or of every
  // point of its sweep.
  void learn(const SuiteChild& c) const {
    const io::Experiment ex = load_checked(c);
    const io::RunDir dir(c.out);
    const RunContext ctx = child_context(c, ex.base.device);
    FeaturesRunOptions fo;
    if (opt_.features_options) fo = opt_.features_options(c);
    if (ex.is_sweep()) {
      const auto s = learn_features_sweep(ex, dir, ctx, fo);
      if (opt_.features_sweep_done) opt_.features_sweep_done(c, ex, s, dir);
    } else {
      const auto s = learn_features(ex.base, dir, ctx, fo);
      if (opt_.features_done) opt_.features_done(c, s, dir);
    }
  }

  // simulate --sample-complexity of one mode.
  void run_monte_carlo(const SuiteChild& c) const {
    const io::Experiment ex = load(c);
    const io::ExperimentConfig& cfg = io::single_config(ex, enum_name(c.command), opt_.quiet, *ctx_.log);
    const io::RunDir dir(c.out);
    const RunContext ctx = child_context(c, cfg.device);
    const io::Problem problem = reduce(cfg, ctx);
    const auto s = sample_complexity(cfg, problem, ctx);
    dir.write_resolved_config(cfg.resolved, enum_name(c.command), ctx.seed, ctx.threads);
    std::string why;
    const bool plotted = io::write_sample_complexity(dir, cfg, s, &why);
    if (opt_.sample_complexity_done) opt_.sample_complexity_done(c, s, plotted, why, dir);
  }

  // MC without and with reduction, and the PINN trained on reduced MC data at
  // each path count (the config's sweep); one plot with the three curves.
  json run_sample_complexity_entry(const io::SuiteEntry& e, const fs::path& cfg, const fs::path& out,
                                   uint64_t seed) const {
    std::vector<std::pair<std::string, json>> mc;
    for (const auto& [mode, paths] : e.mc) {
      std::vector<std::string> sets = e.sets;
      sets.push_back("simulate.sample_complexity.modes=[\"" + mode + "\"]");
      if (full_scale_) sets.push_back("simulate.sample_complexity.paths=" + json(paths).dump());
      const fs::path dir = out / ("mc_" + mode);
      run_monte_carlo({ChildCommand::simulate, cfg, concat(opt_.sets, sets), dir, seed});
      mc.emplace_back(mode, read_metrics(dir));
    }
    run_child({ChildCommand::run, cfg, concat(opt_.sets, e.sets), out / "pinn", seed});
    return io::write_sample_complexity_entry(out, e.title, mc, read_metrics(out / "pinn"));
  }

  const io::SuiteSpec& suite_;
  const RunContext& ctx_;
  const SuiteOptions& opt_;
  bool full_scale_;
  std::string commit_, machine_;
};

// An experiment not run now, from its earlier run in `out`; false when there
// is none, or an incomplete one.
bool earlier_outcome(const io::SuiteEntry& e, const fs::path& out, io::SuiteOutcome* o) {
  const fs::path dir = out / e.id;
  try {
    o->entry = &e;
    o->dir = dir;
    o->reused = true;
    for (const uint64_t seed : e.seeds) o->seed_metrics.push_back(read_metrics(io::seed_dir(dir, seed)));
    o->metrics = e.seeds.empty() ? read_metrics(dir) : o->seed_metrics.front();
    o->wall_s = -1;
    if (fs::exists(dir / "suite_entry.json")) {
      const json rec = io::read_json_file((dir / "suite_entry.json").string());
      if (rec.value("seeds", json::array()) != json(e.seeds)) return false;  // run with other seeds
      o->wall_s = rec["wall_s"].get<double>();
      o->commit = rec.value("commit", "");
      o->machine = rec.value("machine", "");
    } else if (fs::exists(out / "metrics.json")) {  // written by the earlier suite run
      const json earlier = read_metrics(out);
      for (const auto& x : earlier["experiments"])
        if (x["id"] == e.id && x["ok"].get<bool>()) o->wall_s = x["wall_s"].get<double>();
    }
    if (o->wall_s < 0) return false;
    for (size_t j = 0; j < e.variants.size(); ++j)
      o->variants.push_back(read_metrics(dir / ("variant_" + std::to_string(j + 1))));
    return true;
  } catch (const std::exception&) {
    return false;  // no earlier run, or an incomplete one: leave it out of the report
  }
}

}  // namespace

io::SuiteSummary run_suite(const io::SuiteSpec& suite, const RunContext& ctx, const SuiteOptions& opt) {
  Stopwatch total;
  io::SuiteSummary s;
  s.scale = io::suite_scale(opt.sets);
  s.out = opt.out;
  const std::vector<const io::SuiteEntry*> todo = validate(suite, opt);
  std::ostream& log = *opt.log;
  log << "suite: " << todo.size() << " experiments, scale " << s.scale << ", output " << opt.out.string() << "\n";

  const SuiteRunner runner(suite, ctx, opt, io::suite_full_scale(opt.sets));
  std::vector<io::SuiteOutcome> outcomes;
  for (size_t i = 0; i < todo.size(); ++i) {
    const io::SuiteEntry& e = *todo[i];
    log << "\n##### [suite " << i + 1 << "/" << todo.size() << "] " << e.id << ": " << e.title << " (elapsed "
        << format_duration(total.seconds()) << ")\n";
    outcomes.push_back(runner.run_entry(e));
    if (!outcomes.back().error.empty()) ++s.failed;
  }
  s.ran = todo.size();

  // With --only, the report still covers the other experiments, from their
  // earlier runs in the same output folder where those exist.
  for (const auto& e : suite.entries) {
    bool ran = false;
    for (size_t i = 0; i < todo.size(); ++i)
      if (todo[i] == &e) {
        s.shown.push_back(outcomes[i]);
        ran = true;
      }
    io::SuiteOutcome o;
    if (!ran && earlier_outcome(e, opt.out, &o)) s.shown.push_back(std::move(o));
  }
  return s;
}

}  // namespace pirl::pipeline
