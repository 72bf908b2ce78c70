// pipeline::learn_features_sweep (pipeline/features.hpp).
#include <filesystem>

#include "core/error.hpp"
#include "core/timer.hpp"
#include "io/features_report.hpp"
#include "io/json_reader.hpp"
#include "pipeline/features.hpp"

namespace pirl::pipeline {

namespace {

using json = nlohmann::json;

// A point of a sweep that an earlier invocation finished: its metrics.json,
// when its folder holds one written for this very point (the same resolved
// config and seed); null when it has none. A finished run of another config
// is an input error: it would be neither kept nor overwritten silently.
json finished_point(const io::SweepPoint& p, const std::filesystem::path& sub, uint64_t seed) {
  const auto metrics = sub / "metrics.json", config = sub / "config.resolved.json";
  if (!std::filesystem::exists(metrics)) return json();
  json had = std::filesystem::exists(config) ? io::read_json_file(config.string()) : json::object();
  const json run = had.value("run", json::object());
  had.erase("run");
  std::string differs;
  if (run.value("seed", uint64_t(0)) != seed) differs = "the seed (" + run.value("seed", json()).dump() + ")";
  for (auto it = p.config.resolved.begin(); differs.empty() && it != p.config.resolved.end(); ++it)
    if (!had.contains(it.key()) || had[it.key()] != it.value()) differs = "its " + it.key() + " section";
  for (auto it = had.begin(); differs.empty() && it != had.end(); ++it)
    if (!p.config.resolved.contains(it.key())) differs = "its " + it.key() + " section";
  if (!differs.empty())
    throw InputError("--resume: " + sub.string() + " holds a finished run that is not sweep point " + p.label +
                     " (it differs in " + differs + "); remove that folder or choose another --out");
  return io::read_json_file(metrics.string());
}

}  // namespace

FeaturesSweepSummary learn_features_sweep(const io::Experiment& ex, const io::RunDir& dir, const RunContext& ctx,
                                          const FeaturesRunOptions& opt, const std::set<size_t>& only) {
  Stopwatch total;
  dir.write_resolved_config(ex.base.resolved, opt.command, ctx.seed, ctx.threads);
  std::ostream& log = *ctx.log;
  FeaturesSweepSummary out;
  std::vector<io::FeaturesSweepPoint> points;
  for (size_t i = 0; i < ex.points.size(); ++i) {
    if (!only.empty() && !only.count(i)) continue;
    const auto& p = ex.points[i];
    const auto sub = dir.path() / p.slug;
    io::FeaturesSweepPoint point{p.label, p.slug, p.assignment, p.with, json(), false};
    point.metrics = opt.resume ? finished_point(p, sub, ctx.seed) : json();
    const std::string head = "=== features sweep point " + std::to_string(i + 1) + "/" + std::to_string(ex.points.size());
    if (!point.metrics.is_null()) {
      point.kept = true;
      ++out.kept;
      if (!opt.quiet) log << "\n" << head << ": " << p.label << ": finished earlier, kept (" << sub.string() << ")\n";
    } else {
      FeaturesRunOptions po = opt;
      po.resume = opt.resume && has_features_checkpoint(p.config.autoencoder, sub);
      if (!opt.quiet) log << "\n" << head << ": " << p.label << (po.resume ? " (resumed from its checkpoint)" : "") << "\n";
      RunContext pctx = ctx;
      pctx.device = p.config.device;  // the point's own device, as a command's context of its config has
      point.metrics = io::to_json(learn_features(p.config, io::RunDir(sub), pctx, po));
    }
    points.push_back(std::move(point));
  }
  out.ran = points.size();
  if (only.empty()) {
    io::write_features_sweep(dir, ex, points, ctx.seed, total.seconds());
    out.compared = true;
  }
  out.wall_s = total.seconds();
  return out;
}

}  // namespace pirl::pipeline
