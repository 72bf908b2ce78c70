#include "io/bench.hpp"
#include "io/device_spelling.hpp"

#include "core/device.hpp"
#include "core/error.hpp"
#include "io/json_reader.hpp"

using nlohmann::json;

namespace pirl::io {

namespace {

training::BenchCase read_case(const json& item, size_t i, json* resolved) {
  ObjectReader c(item, "cases[" + std::to_string(i) + "]", resolved);
  training::BenchCase b;
  b.name = c.string("name", "case" + std::to_string(i));
  b.points = c.integer_in("points", b.points, 1, 10000000);
  b.data_points = c.integer_in("data_points", b.data_points, 0, 10000000);
  if (b.data_points > b.points)
    throw_input(c.path_of("data_points"), "the data points are among the " + std::to_string(b.points) +
                                              " points (anchors), got " + std::to_string(b.data_points));
  b.k = c.integer_in("k", b.k, 1, 3);
  std::vector<long long> def(b.hidden.begin(), b.hidden.end());
  auto hidden = c.integers("hidden", def);
  b.hidden.clear();
  for (size_t l = 0; l < hidden.size(); ++l) {
    if (hidden[l] < 1 || hidden[l] > 4096)
      throw_input(c.path_of("hidden") + "[" + std::to_string(l) + "]",
                  "expected a width in 1..4096, got " + std::to_string(hidden[l]));
    b.hidden.push_back(hidden[l]);
  }
  b.activation = c.choice("activation", b.activation, {Activation::tanh, Activation::sin, Activation::softplus});
  b.dtype = c.choice("dtype", b.dtype);
  b.steps = c.integer_in("steps", b.steps, 1, 1000000);
  b.second_order = c.choice("second_order", b.second_order);
  c.finish();
  return b;
}

}  // namespace

training::BenchOptions read_bench_options(const std::string& path, const std::vector<std::string>& sets,
                                          const std::optional<std::string>& device, json* resolved) {
  json root = read_json_file(path);
  for (const auto& s : sets) apply_override(root, s);
  ObjectReader r(root, "", resolved);
  training::BenchOptions cfg;
  cfg.name = r.string("name", cfg.name);
  cfg.threads = int(r.integer_in("threads", cfg.threads, 1, 256));
  cfg.repeats = r.integer_in("repeats", cfg.repeats, 1, 1000);
  cfg.warmup_steps = r.integer_in("warmup_steps", cfg.warmup_steps, 0, 100000);
  cfg.device = r.string("device", cfg.device);
  if (device)
    cfg.device = *device;
  else
    validate_device(cfg.device, r.path_of("device"));
  const json& cases = r.raw("cases");
  if (!cases.is_array() || cases.empty()) throw_input("cases", "expected a non-empty array of cases");
  json resolved_cases = json::array();
  for (size_t i = 0; i < cases.size(); ++i) {
    json rc;
    cfg.cases.push_back(read_case(cases[i], i, &rc));
    resolved_cases.push_back(rc);
  }
  r.record("cases", resolved_cases);
  r.finish();
  return cfg;
}

json to_json(const training::BenchSummary& s) {
  json metrics;
  metrics["machine"] = s.machine;
  metrics["isa"] = s.isa;
  metrics["threads"] = s.threads;
  metrics["blas_threads"] = s.blas_threads;
  metrics["device"] = s.device;
  metrics["repeats"] = s.repeats;
  metrics["cases"] = json::array();
  for (const auto& r : s.cases) {
    const auto& b = r.bench;
    json c;
    c["name"] = b.name;
    c["points"] = b.points;
    c["data_points"] = b.data_points;
    c["k"] = b.k;
    c["hidden"] = b.hidden;
    c["activation"] = enum_name(b.activation);
    c["dtype"] = enum_name(b.dtype);
    c["steps"] = b.steps;
    c["second_order"] = enum_name(b.second_order);
    c["autograd_ms"] = r.autograd_ms;
    c["jet_ms"] = r.jet_ms;
    c["speedup"] = r.speedup();
    c["autograd_ms_min"] = r.autograd_ms_min;
    c["jet_ms_min"] = r.jet_ms_min;
    c["autograd_ms_repeats"] = r.autograd_ms_repeats;
    c["jet_ms_repeats"] = r.jet_ms_repeats;
    c["flops_per_step"] = r.flops_per_step;
    c["autograd_gflops"] = r.autograd_gflops();
    c["jet_gflops"] = r.jet_gflops();
    c["first_loss_rel_diff"] = r.first_loss_rel_diff;
    metrics["cases"].push_back(c);
  }
  return metrics;
}

}  // namespace pirl::io
