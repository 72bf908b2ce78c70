// pirl bench CONFIG: one PINN training step by the autograd jet and by the
// fused jet, timed side by side in one process.
//
// The config is a small schema of its own (not an experiment config):
//   {"name": "...", "threads": 1, "repeats": 5, "warmup_steps": 10,
//    "cases": [{"name": "...", "points": 1100, "data_points": 100, "k": 2,
//               "hidden": [32, 32, 32], "activation": "tanh",
//               "dtype": "float32", "steps": 100,
//               "second_order": "generator"}, ...]}
// A step is what the trainer does: the jet on all `points` (collocation
// points and, as with train.anchors, the trainer's default, the
// `data_points` data points among them), the value-PDE residual
// r u - u_t - sum drift_i u_i - 1/2 sum alpha_i u_ii on all of them, a data
// MSE term on the jet's values at the data points, loss.backward() and an
// Adam step (training::FusedAdam, the trainer's optimiser). Both paths take
// the same step; only the jet differs. second_order picks the jet's mode
// (models/pinn.hpp):
//   "generator" (the default, the trainer's way): the whole operator
//       u_t + sum drift_i u_i + 1/2 sum alpha_i u_ii as one stream of the
//       fused jet, with no first-order stream along t (4 streams for k = 2);
//   "weighted": alpha as per-point weights, one second-order stream, the
//       first derivatives along every input (5 streams);
//   "diagonal": the k diagonal second derivatives, weighted afterwards (6).
// Autograd forms the same sums from its full gradient and diagonal.
//
// metrics.json: machine, isa, threads, and per case cases[i].autograd_ms,
// cases[i].jet_ms (median ms/step over the repeats), cases[i].speedup
// (autograd_ms / jet_ms), the minima, flops_per_step and the GFLOP/s of each
// path (the jet's analytic count, models::jet_flops, over the step time).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>

#include <torch/torch.h>

#include "app/commands.hpp"
#include "core/device.hpp"
#include "core/error.hpp"
#include "core/machine.hpp"
#include "core/threads.hpp"
#include "core/timer.hpp"
#include "io/json_reader.hpp"
#include "models/jet.hpp"
#include "training/fused_adam.hpp"

namespace pirl::app {
namespace {

struct BenchCase {
  std::string name;
  int64_t points = 1100;     // points of the jet and the residual (data points included)
  int64_t data_points = 100;  // of `points`, those with a data term (anchors)
  int64_t k = 2;             // features; the network has k + 1 inputs
  std::vector<int64_t> hidden = {32, 32, 32};
  std::string activation = "tanh";
  std::string dtype = "float32";
  int64_t steps = 100;  // timed steps per repeat and path
  std::string second_order = "generator";  // "generator" | "weighted" | "diagonal"
};

struct BenchConfig {
  std::string name = "pinn_step";
  int threads = 1;          // intra-op threads of LibTorch
  int64_t repeats = 5;      // alternating timed rounds per case
  int64_t warmup_steps = 10;
  std::string device = "cpu";  // --device overrides it
  std::vector<BenchCase> cases;
};

BenchConfig read_bench_config(const CommandArgs& a, nlohmann::json* resolved) {
  nlohmann::json root = io::read_json_file(a.config_path);
  for (const auto& s : a.sets) io::apply_override(root, s);
  io::ObjectReader r(root, "", resolved);
  BenchConfig cfg;
  cfg.name = r.string("name", cfg.name);
  cfg.threads = int(r.integer_in("threads", cfg.threads, 1, 256));
  cfg.repeats = r.integer_in("repeats", cfg.repeats, 1, 1000);
  cfg.warmup_steps = r.integer_in("warmup_steps", cfg.warmup_steps, 0, 100000);
  cfg.device = r.string("device", cfg.device);
  if (a.device_given)
    cfg.device = a.device;
  else
    validate_device(cfg.device, r.path_of("device"));
  const nlohmann::json& cases = r.raw("cases");
  if (!cases.is_array() || cases.empty()) throw_input("cases", "expected a non-empty array of cases");
  nlohmann::json resolved_cases = nlohmann::json::array();
  for (size_t i = 0; i < cases.size(); ++i) {
    std::string path = "cases[" + std::to_string(i) + "]";
    nlohmann::json rc;
    io::ObjectReader c(cases[i], path, &rc);
    BenchCase b;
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
    b.activation = c.choice("activation", b.activation, {"tanh", "sin", "softplus"});
    b.dtype = c.choice("dtype", b.dtype, {"float32", "float64"});
    b.steps = c.integer_in("steps", b.steps, 1, 1000000);
    b.second_order = c.choice("second_order", b.second_order, {"generator", "weighted", "diagonal"});
    c.finish();
    resolved_cases.push_back(rc);
    cfg.cases.push_back(b);
  }
  r.record("cases", resolved_cases);
  r.finish();
  return cfg;
}

models::JetMode jet_mode(const std::string& second_order) {
  if (second_order == "weighted") return models::JetMode::weighted;
  if (second_order == "diagonal") return models::JetMode::diagonal;
  return models::JetMode::generator;
}

// One training setup: its own network, optimiser and (shared) data.
struct Trainer {
  models::PinnMlp net{nullptr};
  std::unique_ptr<training::FusedAdam> adam;
  models::DerivativePath path = models::DerivativePath::autograd;
  int64_t k = 0, data_points = 0;
  models::JetMode mode = models::JetMode::generator;
  torch::Tensor z, target, cost, drift, alpha;  // z: the data points first, then collocation points
  torch::Tensor half_alpha, first_order;        // the generator's coefficients: alpha / 2, (drift, 1)

  double step() {
    adam->zero_grad();
    if (mode == models::JetMode::generator) {
      models::MlpJet j = models::mlp_jet(net, z, k, path, half_alpha, first_order);
      return finish(j, cost * j.value - j.generator);
    }
    const bool weighted = mode == models::JetMode::weighted;
    models::MlpJet j = models::mlp_jet(net, z, k, path, weighted ? alpha : torch::Tensor());
    auto u_t = j.grad.select(1, k).unsqueeze(1);
    auto second = weighted ? j.hess_weighted : (alpha * j.hess_diag).sum(1, true);
    return finish(j, cost * j.value - u_t - (drift * j.grad.narrow(1, 0, k)).sum(1, true) - 0.5 * second);
  }

  double finish(const models::MlpJet& j, const torch::Tensor& residual) {
    auto loss = residual.pow(2).mean();
    if (data_points > 0) loss = loss + (j.value.narrow(0, 0, data_points) - target).pow(2).mean();
    loss.backward();
    adam->step();
    double v = loss.item<double>();
    if (!std::isfinite(v)) throw RuntimeFailure("bench: non-finite loss");
    return v;
  }
};

Trainer make_trainer(const BenchCase& b, models::DerivativePath path, uint64_t seed, c10::Device device) {
  auto dtype = b.dtype == "float64" ? torch::kDouble : torch::kFloat;
  auto opt = torch::TensorOptions().dtype(dtype);  // drawn on the CPU generator, then moved: the same data anywhere
  Trainer t;
  t.path = path;
  t.k = b.k;
  t.mode = jet_mode(b.second_order);
  models::PinnOptions po;
  po.inputs = b.k + 1;
  po.hidden = b.hidden;
  po.activation = b.activation;
  torch::manual_seed(seed);  // both paths start from the same network
  t.net = models::PinnMlp(po);
  t.net->to(device, dtype);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 1);
  // Normalised inputs in [-1, 1]; value-3d-like coefficients: quadratic cost,
  // linear drift, constant diffusion per feature.
  t.data_points = b.data_points;
  t.z = torch::rand({b.points, b.k + 1}, gen, opt) * 2 - 1;
  t.target = t.z.narrow(0, 0, b.data_points).narrow(1, 0, b.k).pow(2).sum(1, true);
  auto xi = t.z.narrow(1, 0, b.k);
  t.cost = 0.5 * xi.pow(2).sum(1, true);
  t.drift = xi.clone();
  t.alpha = torch::arange(1, b.k + 1, opt).expand({b.points, b.k}).contiguous();  // per point, as in the trainer
  t.half_alpha = 0.5 * t.alpha;
  t.first_order = torch::cat({t.drift, torch::ones({b.points, 1}, opt)}, 1);
  for (auto* x : {&t.z, &t.target, &t.cost, &t.drift, &t.alpha, &t.half_alpha, &t.first_order}) *x = x->to(device);
  t.adam = std::make_unique<training::FusedAdam>(t.net->parameters(), torch::optim::AdamOptions(1e-3));
  return t;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double ms_per_step(Trainer& t, int64_t steps) {
  Stopwatch clock;
  for (int64_t s = 0; s < steps; ++s) t.step();
  return 1e3 * clock.seconds() / double(steps);
}

}  // namespace

int run_bench(const CommandArgs& a) {
  Stopwatch total;
  nlohmann::json resolved;
  BenchConfig cfg = read_bench_config(a, &resolved);
  io::RunDir dir(a.out_given ? a.out : std::filesystem::path("runs") / cfg.name / a.command);
  set_compute_threads(cfg.threads);  // LibTorch's pool and OpenBLAS's: both paths on `threads` cores

  const std::string machine = cpu_model_name();
  nlohmann::json metrics;
  metrics["machine"] = machine;
  metrics["isa"] = models::to_string(models::jet_isa_selected());
  metrics["threads"] = at::get_num_threads();
  metrics["blas_threads"] = blas_threads();  // -1: not OpenBLAS
  metrics["device"] = cfg.device;
  metrics["repeats"] = cfg.repeats;
  metrics["cases"] = nlohmann::json::array();
  std::printf("machine  %s (jet kernels: %s), %d intra-op thread(s), BLAS threads %d\n", machine.c_str(),
              models::to_string(models::jet_isa_selected()).c_str(), at::get_num_threads(), blas_threads());
  std::printf("%-14s %6s %2s %-10s %-8s %7s | %11s %11s | %7s | %8s %8s\n", "case", "points", "k", "hidden", "dtype",
              "MFLOP", "autograd ms", "jet ms", "speedup", "AG GF/s", "jet GF/s");

  for (const auto& b : cfg.cases) {
    models::PinnOptions po;
    po.inputs = b.k + 1;
    po.hidden = b.hidden;
    po.activation = b.activation;
    // The bench names the jet explicitly: an unsupported case is an input error.
    const c10::Device device(cfg.device);
    auto jet_path = models::resolve_derivatives(po, b.k, "jet", &std::cerr, device);
    Trainer ag = make_trainer(b, models::DerivativePath::autograd, a.seed, device);
    Trainer jet = make_trainer(b, jet_path, a.seed, device);

    // Both paths start from the same network and data: their first losses
    // agree up to rounding, a cheap check that the two compute the same step.
    double l_ag = ag.step(), l_jet = jet.step();
    double loss_rel_diff = std::abs(l_ag - l_jet) / std::max(std::abs(l_ag), 1e-300);
    for (int64_t s = 1; s < cfg.warmup_steps; ++s) {
      ag.step();
      jet.step();
    }
    // Alternate the paths so that load from other processes hits both alike.
    std::vector<double> ms_ag, ms_jet;
    for (int64_t r = 0; r < cfg.repeats; ++r) {
      ms_ag.push_back(ms_per_step(ag, b.steps));
      ms_jet.push_back(ms_per_step(jet, b.steps));
    }
    double t_ag = median(ms_ag), t_jet = median(ms_jet);
    double flops = models::jet_flops(po, b.k, b.points, jet_mode(b.second_order));
    nlohmann::json c;
    c["name"] = b.name;
    c["points"] = b.points;
    c["data_points"] = b.data_points;
    c["k"] = b.k;
    c["hidden"] = b.hidden;
    c["activation"] = b.activation;
    c["dtype"] = b.dtype;
    c["steps"] = b.steps;
    c["second_order"] = b.second_order;
    c["autograd_ms"] = t_ag;
    c["jet_ms"] = t_jet;
    c["speedup"] = t_ag / t_jet;
    c["autograd_ms_min"] = *std::min_element(ms_ag.begin(), ms_ag.end());
    c["jet_ms_min"] = *std::min_element(ms_jet.begin(), ms_jet.end());
    c["autograd_ms_repeats"] = ms_ag;
    c["jet_ms_repeats"] = ms_jet;
    c["flops_per_step"] = flops;
    c["autograd_gflops"] = flops / (t_ag * 1e6);
    c["jet_gflops"] = flops / (t_jet * 1e6);
    c["first_loss_rel_diff"] = loss_rel_diff;
    metrics["cases"].push_back(c);

    std::string hidden;
    for (size_t l = 0; l < b.hidden.size(); ++l) hidden += (l ? "x" : "") + std::to_string(b.hidden[l]);
    std::printf("%-14s %6lld %2lld %-10s %-8s %7.1f | %11.3f %11.3f | %6.2fx | %8.2f %8.2f\n", b.name.c_str(),
                (long long)b.points, (long long)b.k, hidden.c_str(), b.dtype.c_str(), flops * 1e-6, t_ag, t_jet,
                t_ag / t_jet, flops / (t_ag * 1e6), flops / (t_jet * 1e6));
    std::fflush(stdout);
  }
  metrics["wall_s"] = total.seconds();
  dir.write_resolved_config(resolved, a.command, a.seed, cfg.threads);
  dir.write_json("metrics.json", metrics);
  std::cout << "wrote " << dir.path().string() << "/{config.resolved.json,metrics.json} in " << total.seconds()
            << " s\n";
  return 0;
}

}  // namespace pirl::app
