// pirl bench CONFIG: one PINN training step by the autograd jet and by the
// fused jet, timed side by side in one process (training/bench.hpp; the
// config's schema and metrics.json: io/bench.hpp).
#include <cstdio>
#include <iostream>
#include <optional>

#include "app/commands.hpp"
#include "core/timer.hpp"
#include "io/bench.hpp"
#include "training/bench.hpp"

namespace pirl::app {

namespace {

void print_start(const training::BenchSummary& s) {
  std::printf("machine  %s (jet kernels: %s), %d intra-op thread(s), BLAS threads %d\n", s.machine.c_str(),
              s.isa.c_str(), s.threads, s.blas_threads);
  std::printf("%-14s %6s %2s %-10s %-8s %7s | %11s %11s | %7s | %8s %8s\n", "case", "points", "k", "hidden", "dtype",
              "MFLOP", "autograd ms", "jet ms", "speedup", "AG GF/s", "jet GF/s");
}

void print_case(const training::BenchSummary& s) {
  const training::BenchResult& r = s.cases.back();
  const training::BenchCase& b = r.bench;
  std::string hidden;
  for (size_t l = 0; l < b.hidden.size(); ++l) hidden += (l ? "x" : "") + std::to_string(b.hidden[l]);
  std::printf("%-14s %6lld %2lld %-10s %-8s %7.1f | %11.3f %11.3f | %6.2fx | %8.2f %8.2f\n", b.name.c_str(),
              (long long)b.points, (long long)b.k, hidden.c_str(), enum_name(b.dtype), r.flops_per_step * 1e-6,
              r.autograd_ms, r.jet_ms, r.speedup(), r.autograd_gflops(), r.jet_gflops());
  std::fflush(stdout);
}

}  // namespace

int run_bench(const CommandArgs& a) {
  Stopwatch total;
  nlohmann::json resolved;
  training::BenchOptions opt = io::read_bench_options(
      a.config_path, a.sets, a.device_given ? std::optional<std::string>(a.device) : std::nullopt, &resolved);
  io::RunDir dir(a.out_given ? a.out : std::filesystem::path("runs") / opt.name / a.command);
  opt.seed = a.seed;
  opt.on_start = print_start;
  opt.on_case = print_case;
  const training::BenchSummary s = training::run_bench(opt);
  nlohmann::json metrics = io::to_json(s);
  metrics["wall_s"] = total.seconds();
  dir.write_resolved_config(resolved, a.command, a.seed, opt.threads);
  dir.write_json("metrics.json", metrics);
  std::cout << "wrote " << dir.path().string() << "/{config.resolved.json,metrics.json} in " << total.seconds()
            << " s\n";
  return 0;
}

}  // namespace pirl::app
