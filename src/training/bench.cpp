#include "training/bench.hpp"

#include <algorithm>
#include <cmath>
#include <memory>

#include <torch/torch.h>

#include "core/error.hpp"
#include "core/machine.hpp"
#include "core/threads.hpp"
#include "core/timer.hpp"
#include "models/jet.hpp"
#include "training/fused_adam.hpp"

namespace pirl::training {

namespace {

// One training setup: its own network, optimiser and (shared) data.
struct StepRunner {
  models::PinnMlp net{nullptr};
  std::unique_ptr<FusedAdam> adam;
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

models::PinnOptions network_of(const BenchCase& b) {
  models::PinnOptions po;
  po.inputs = b.k + 1;
  po.hidden = b.hidden;
  po.activation = b.activation;
  return po;
}

StepRunner make_runner(const BenchCase& b, models::DerivativePath path, uint64_t seed, c10::Device device) {
  auto dtype = b.dtype == FloatType::float64 ? torch::kDouble : torch::kFloat;
  auto opt = torch::TensorOptions().dtype(dtype);  // drawn on the CPU generator, then moved: the same data anywhere
  StepRunner t;
  t.path = path;
  t.k = b.k;
  t.mode = b.second_order;
  // Both paths start from the same network, drawn from a generator of its own.
  t.net = models::PinnMlp(network_of(b), at::make_generator<at::CPUGeneratorImpl>(seed));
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
  t.adam = std::make_unique<FusedAdam>(t.net->parameters(), torch::optim::AdamOptions(1e-3));
  return t;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double ms_per_step(StepRunner& t, int64_t steps) {
  Stopwatch clock;
  for (int64_t s = 0; s < steps; ++s) t.step();
  return 1e3 * clock.seconds() / double(steps);
}

BenchResult bench_case(const BenchCase& b, const BenchOptions& opt) {
  const models::PinnOptions po = network_of(b);
  // The bench names the jet explicitly: an unsupported case is an input error.
  const c10::Device device(opt.device);
  auto jet_path = models::resolve_derivatives(po, b.k, models::Derivatives::jet, opt.log, device);
  StepRunner ag = make_runner(b, models::DerivativePath::autograd, opt.seed, device);
  StepRunner jet = make_runner(b, jet_path, opt.seed, device);

  // Both paths start from the same network and data: their first losses
  // agree up to rounding, a cheap check that the two compute the same step.
  BenchResult r;
  r.bench = b;
  double l_ag = ag.step(), l_jet = jet.step();
  r.first_loss_rel_diff = std::abs(l_ag - l_jet) / std::max(std::abs(l_ag), 1e-300);
  for (int64_t s = 1; s < opt.warmup_steps; ++s) {
    ag.step();
    jet.step();
  }
  // Alternate the paths so that load from other processes hits both alike.
  for (int64_t i = 0; i < opt.repeats; ++i) {
    r.autograd_ms_repeats.push_back(ms_per_step(ag, b.steps));
    r.jet_ms_repeats.push_back(ms_per_step(jet, b.steps));
  }
  r.autograd_ms = median(r.autograd_ms_repeats);
  r.jet_ms = median(r.jet_ms_repeats);
  r.autograd_ms_min = *std::min_element(r.autograd_ms_repeats.begin(), r.autograd_ms_repeats.end());
  r.jet_ms_min = *std::min_element(r.jet_ms_repeats.begin(), r.jet_ms_repeats.end());
  r.flops_per_step = models::jet_flops(po, b.k, b.points, b.second_order);
  return r;
}

}  // namespace

BenchSummary run_bench(const BenchOptions& opt) {
  set_compute_threads(opt.threads);  // LibTorch's pool and OpenBLAS's: both paths on `threads` cores
  BenchSummary s;
  s.machine = cpu_model_name();
  s.isa = models::to_string(models::jet_isa_selected());
  s.threads = at::get_num_threads();
  s.blas_threads = blas_threads();
  s.device = opt.device;
  s.repeats = opt.repeats;
  if (opt.on_start) opt.on_start(s);
  for (const auto& b : opt.cases) {
    s.cases.push_back(bench_case(b, opt));
    if (opt.on_case) opt.on_case(s);
  }
  return s;
}

}  // namespace pirl::training
