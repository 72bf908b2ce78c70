#include "sampling/sampler.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <functional>
#include <limits>
#include <mutex>
#include <sstream>

#include "core/error.hpp"
#include "core/interrupt.hpp"
#include "core/parallel_for.hpp"
#include "core/progress.hpp"
#include "core/rng_streams.hpp"
#include "core/timer.hpp"
#include "sampling/normals.hpp"
#include "sampling/simd.hpp"

namespace pirl::sampling {

using reduction::ProblemKind;

namespace {

// Paths advanced together: a sub-block of a block. Rows of the state are
// kLanes contiguous doubles, so every per-row operation is a vector op over
// paths, and a 1000-d sub-block state (2 × 125 KiB) stays in L2.
constexpr int kLanes = 16;
// Blocks of one start point are grouped into at most this many tasks, each
// merging its blocks in order; the grouping depends only on the path count.
constexpr int64_t kMaxChunksPerStart = 16;
// Full-dimensional rows whose normals are generated at once (8 KiB).
constexpr int kRowChunk = 64;

std::string show_num(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

// ---------------------------------------------------------------- statistics

// Mean and sum of squared deviations of w, where w = exp(v − shift) in log
// space (path-integral weights) and w = v otherwise (survival weights).
struct Moments {
  double shift = 0.0;
  double mean = 0.0;
  double m2 = 0.0;
  int64_t n = 0;
};

Moments block_moments(const double* v, int count, bool log_space) {
  Moments r;
  r.n = count;
  if (log_space) {
    r.shift = -std::numeric_limits<double>::infinity();
    for (int i = 0; i < count; ++i) r.shift = std::max(r.shift, v[i]);
  }
  double w[kLanes];
  double sum = 0.0;
  for (int i = 0; i < count; ++i) {
    w[i] = log_space ? std::exp(v[i] - r.shift) : v[i];
    sum += w[i];
  }
  r.mean = sum / double(count);
  for (int i = 0; i < count; ++i) r.m2 += (w[i] - r.mean) * (w[i] - r.mean);
  return r;
}

// Chan et al.'s pairwise update, after bringing both to a common shift.
void merge(Moments& a, const Moments& b, bool log_space) {
  if (b.n == 0) return;
  if (a.n == 0) {
    a = b;
    return;
  }
  double bmean = b.mean, bm2 = b.m2;
  if (log_space && a.shift != b.shift) {
    const double s = std::max(a.shift, b.shift);
    const double fa = std::exp(a.shift - s), fb = std::exp(b.shift - s);
    a.mean *= fa;
    a.m2 *= fa * fa;
    bmean *= fb;
    bm2 *= fb * fb;
    a.shift = s;
  }
  const int64_t n = a.n + b.n;
  const double delta = bmean - a.mean;
  a.mean += delta * double(b.n) / double(n);
  a.m2 += bm2 + delta * delta * double(a.n) * double(b.n) / double(n);
  a.n = n;
}

void fill_row(DataRow& row, const Moments& m, ProblemKind problem) {
  row.n_paths = m.n;
  const double n = double(m.n);
  const double se_w = m.n > 1 ? std::sqrt(m.m2 / (n - 1.0) / n) : 0.0;
  if (problem == ProblemKind::value) {
    row.log_value = m.shift + std::log(m.mean);
    row.value = std::exp(row.log_value);
    row.stderr_value = std::exp(m.shift) * se_w;
    row.stderr_log = se_w / m.mean;  // SE of V̄ = −log φ̄ by the delta method
  } else {
    row.value = m.mean;
    row.stderr_value = se_w;
  }
}

// ---------------------------------------------------------------- cost on lanes

// r(ξ), r_T(ξ) and the barrier pieces for kLanes paths; ξ is k×kLanes.
class CostLanes {
 public:
  explicit CostLanes(const systems::FeatureCost& cost) {
    const auto& s = cost.spec();
    quadratic_ = cost.is_quadratic();
    if (cost.module_terminal()) module_terminal_ = &cost;
    if (cost.module_running()) {
      // The problem module's r(ξ): one batched call per sub-block and step.
      module_ = &cost;
      quadratic_ = false;
      k_ = cost.dim();
      if (s.running_method == "barrier") {  // safety: one piece, the barrier itself
        C_ = Eigen::MatrixXd::Zero(1, k_);
        d_ = Eigen::VectorXd::Zero(1);
      }
    } else if (cost.decoder()) {
      build_table(*cost.decoder());
      quadratic_ = false;
    } else if (quadratic_) {
      w_ = s.weights;
      wT_ = s.terminal_weights.size() ? s.terminal_weights : s.weights;
      k_ = int(w_.size());
    } else {
      C_ = s.C;
      d_ = s.d;
      k_ = int(C_.cols());
    }
  }
  int k() const { return k_; }
  int pieces() const { return quadratic_ || decoder_ || (module_ && C_.rows() == 0) ? 0 : int(C_.rows()); }
  const Eigen::MatrixXd& C() const { return C_; }

  void running(const double* xi, double* out) const { eval(xi, out, w_); }
  void terminal(const double* xi, double* out) const {
    if (module_terminal_) return module_terminal_->terminal_lanes(xi, kLanes, out);
    eval(xi, out, wT_);
  }
  // g_j(ξ) = C_j·ξ + d_j for every piece j (J×kLanes); a module barrier is
  // one piece, its value.
  void piece_values(const double* xi, double* g) const {
    if (module_) return module_->running_lanes(xi, kLanes, g);
    for (int j = 0; j < C_.rows(); ++j) {
      double* gj = g + j * kLanes;
      for (int l = 0; l < kLanes; ++l) gj[l] = d_[j];
      for (int i = 0; i < k_; ++i) {
        const double c = C_(j, i);
        if (c == 0.0) continue;
        const double* x = xi + i * kLanes;
        for (int l = 0; l < kLanes; ++l) gj[l] += c * x[l];
      }
    }
  }

 private:
  // A learned decoder cost (systems/cost.hpp): g is tabulated once over its
  // clamping box, where r̂ = g(clamp(ξ)) varies, and interpolated
  // multilinearly (error ~ h²|g''|/8, about 1e-5 of the cost's range at
  // these sizes); beyond the box the table's edge is r̂ itself. A network
  // evaluation per path step would cost ~100x more. k > 3 evaluates g directly.
  void build_table(const systems::DecoderNet& d) {
    decoder_ = true;
    k_ = d.k();
    net_ = &d;
    if (k_ > 3) return;
    points_ = k_ == 1 ? 2049 : k_ == 2 ? 257 : 65;
    lo_ = d.clamp_lo();
    h_ = (d.clamp_hi() - lo_) / double(points_ - 1);
    int64_t total = 1;
    for (int i = k_ - 1; i >= 0; --i) {  // last feature fastest
      stride_[i] = total;
      total *= points_;
    }
    table_.resize(size_t(total));
    Eigen::VectorXd xi(k_);
    for (int64_t q = 0; q < total; ++q) {
      int64_t r = q;
      for (int i = k_ - 1; i >= 0; --i) {  // last feature fastest
        xi[i] = lo_[i] + double(r % points_) * h_[i];
        r /= points_;
      }
      table_[size_t(q)] = d.net(xi);
    }
  }
  void eval_decoder(const double* xi, double* out) const {
    if (table_.empty()) {
      Eigen::VectorXd x(k_);
      for (int l = 0; l < kLanes; ++l) {
        for (int i = 0; i < k_; ++i) x[i] = xi[i * kLanes + l];
        out[l] = (*net_)(x);
      }
      return;
    }
    for (int l = 0; l < kLanes; ++l) {
      int64_t base = 0;
      double f[3] = {0, 0, 0};
      for (int i = 0; i < k_; ++i) {
        double u = (xi[i * kLanes + l] - lo_[i]) / h_[i];
        u = std::min(std::max(u, 0.0), double(points_ - 1));
        const int64_t c = std::min<int64_t>(int64_t(u), points_ - 2);
        f[i] = u - double(c);
        base += c * stride_[i];
      }
      double v = 0.0;
      for (int corner = 0; corner < (1 << k_); ++corner) {
        double w = 1.0;
        int64_t idx = base;
        for (int i = 0; i < k_; ++i) {
          const bool up = (corner >> i) & 1;
          w *= up ? f[i] : 1.0 - f[i];
          idx += up ? stride_[i] : 0;
        }
        v += w * table_[size_t(idx)];
      }
      out[l] = v;
    }
  }

  void eval(const double* xi, double* out, const Eigen::VectorXd& w) const {
    if (module_) return module_->running_lanes(xi, kLanes, out);
    if (decoder_) return eval_decoder(xi, out);
    if (quadratic_) {
      for (int l = 0; l < kLanes; ++l) out[l] = 0.0;
      for (int i = 0; i < k_; ++i) {
        const double wi = w[i];
        const double* x = xi + i * kLanes;
        for (int l = 0; l < kLanes; ++l) out[l] += wi * x[l] * x[l];
      }
      return;
    }
    double g[kLanes];
    for (int l = 0; l < kLanes; ++l) out[l] = std::numeric_limits<double>::infinity();
    for (int j = 0; j < C_.rows(); ++j) {
      for (int l = 0; l < kLanes; ++l) g[l] = d_[j];
      for (int i = 0; i < k_; ++i) {
        const double* x = xi + i * kLanes;
        for (int l = 0; l < kLanes; ++l) g[l] += C_(j, i) * x[l];
      }
      for (int l = 0; l < kLanes; ++l) out[l] = std::min(out[l], g[l]);
    }
  }

  bool quadratic_ = true;
  bool decoder_ = false;
  const systems::FeatureCost* module_ = nullptr;           // module r(ξ): owned by the caller, outlives the sampling
  const systems::FeatureCost* module_terminal_ = nullptr;  // module r_T(ξ)
  const systems::DecoderNet* net_ = nullptr;  // decoder: owned by the FeatureCost, which outlives the sampling
  int64_t points_ = 0;                         // decoder table: nodes per feature
  int64_t stride_[3] = {0, 0, 0};              // decoder table: index step of each feature
  Eigen::VectorXd lo_, h_;
  std::vector<double> table_;
  int k_ = 0;
  Eigen::VectorXd w_, wT_, d_;
  Eigen::MatrixXd C_;
};

// ---------------------------------------------------------------- numerical guard

// True when all n values are finite: x * 0 is 0 for finite x and NaN for
// ±inf or NaN, so one vectorisable sum tests them all.
PIRL_INLINE bool all_finite(const double* x, int n) {
  double z = 0.0;
  for (int i = 0; i < n; ++i) z += x[i] * 0.0;
  return z == 0.0;
}

// Thrown inside a kernel at the first non-finite value; run_plan adds the
// start point and block and turns it into a RuntimeFailure.
struct NonFinite {
  int step = 0;
  std::string what;  // "xi_2 = inf", "path cost S = inf"
};

[[noreturn]] void throw_non_finite(int step, const double* x, int rows, const char* name) {
  for (int r = 0; r < rows; ++r)
    for (int l = 0; l < kLanes; ++l)
      if (!std::isfinite(x[r * kLanes + l]))
        throw NonFinite{step, std::string(name) + (rows > 1 || name[0] == 'x' ? "_" + std::to_string(r + 1) : "") +
                                  " = " + show_num(x[r * kLanes + l]) + " (lane " + std::to_string(l) + ")"};
  throw NonFinite{step, std::string(name) + " is not finite"};
}

// ---------------------------------------------------------------- path functionals

// Turns feature paths into the recorded values: log-weights −S (value) or
// survival weights (safety), at the grid horizons. One per sub-block.
class Functional {
 public:
  Functional(ProblemKind problem, const CostLanes& cost, const SimulateOptions& opt,
             const std::vector<int>& slot_at_step, const std::vector<double>& bridge_nu, double dt)
      : problem_(problem),
        cost_(cost),
        trapezoid_(opt.quadrature == Quadrature::trapezoid),
        bridge_(opt.bridge && problem == ProblemKind::safety),
        slot_at_step_(slot_at_step),
        nu_(bridge_nu),
        dt_(dt),
        J_(cost.pieces()),
        g_prev_(size_t(std::max(1, J_)) * kLanes),
        g_(size_t(std::max(1, J_)) * kLanes) {}

  // ξ₀ (k×kLanes); writes the horizon-0 slot if there is one. `r_now`
  // (kLanes, may be null) gives the running cost, or the one barrier piece,
  // at ξ₀ already computed for a whole block.
  void start(const double* xi, double* rec, const double* r_now = nullptr) {
    if (!all_finite(xi, cost_.k() * kLanes)) throw_non_finite(0, xi, cost_.k(), "xi");
    if (problem_ == ProblemKind::value) {
      if (r_now) std::copy(r_now, r_now + kLanes, r_prev_);
      else cost_.running(xi, r_prev_);
      for (int l = 0; l < kLanes; ++l) s_[l] = 0.0;
    } else {
      if (r_now) std::copy(r_now, r_now + kLanes, g_prev_.data());
      else cost_.piece_values(xi, g_prev_.data());
      for (int l = 0; l < kLanes; ++l) w_[l] = 1.0;
      for (int j = 0; j < J_; ++j)
        for (int l = 0; l < kLanes; ++l)
          if (g_prev_[size_t(j * kLanes + l)] < 0.0) w_[l] = 0.0;
    }
    record(0, xi, rec);
  }

  // ξ after `step` Euler steps. `nu_now` (J×kLanes, may be null) overrides
  // the bridge variance per lane (state-dependent α of a reduced model).
  void advance(int step, const double* xi, double* rec, const double* nu_now = nullptr,
               const double* r_now = nullptr) {
    if (!all_finite(xi, cost_.k() * kLanes)) throw_non_finite(step, xi, cost_.k(), "xi");
    if (problem_ == ProblemKind::value) {
      double r[kLanes];
      if (r_now) std::copy(r_now, r_now + kLanes, r);
      else cost_.running(xi, r);
      if (trapezoid_) {
        for (int l = 0; l < kLanes; ++l) s_[l] += 0.5 * (r_prev_[l] + r[l]) * dt_;
      } else {
        for (int l = 0; l < kLanes; ++l) s_[l] += r_prev_[l] * dt_;
      }
      for (int l = 0; l < kLanes; ++l) r_prev_[l] = r[l];
    } else {
      if (r_now) std::copy(r_now, r_now + kLanes, g_.data());
      else cost_.piece_values(xi, g_.data());
      for (int j = 0; j < J_; ++j) {
        const double* gp = g_prev_.data() + j * kLanes;
        const double* g = g_.data() + j * kLanes;
        for (int l = 0; l < kLanes; ++l) {
          if (g[l] < 0.0) w_[l] = 0.0;  // discrete monitoring: out at the step's end
        }
        if (bridge_) {
          // P(a Brownian bridge from g_prev to g with variance ν dt touches 0).
          for (int l = 0; l < kLanes; ++l) {
            const double nu = nu_now ? nu_now[j * kLanes + l] : nu_[size_t(j)];
            if (w_[l] > 0.0 && nu > 0.0) w_[l] *= 1.0 - std::exp(-2.0 * gp[l] * g[l] / (nu * dt_));
          }
        }
      }
      std::swap(g_prev_, g_);
    }
    record(step, xi, rec);
  }

 private:
  void record(int step, const double* xi, double* rec) {
    const int slot = slot_at_step_[size_t(step)];
    if (slot < 0) return;
    double* out = rec + slot * kLanes;
    if (problem_ == ProblemKind::value) {
      double rt[kLanes];
      cost_.terminal(xi, rt);
      for (int l = 0; l < kLanes; ++l) out[l] = -(s_[l] + rt[l]);
      if (!all_finite(out, kLanes)) throw_non_finite(step, out, 1, "-S (minus the path cost)");
    } else {
      for (int l = 0; l < kLanes; ++l) out[l] = w_[l];
    }
  }

  ProblemKind problem_;
  const CostLanes& cost_;
  bool trapezoid_, bridge_;
  const std::vector<int>& slot_at_step_;
  const std::vector<double>& nu_;
  double dt_;
  int J_;
  double r_prev_[kLanes] = {}, s_[kLanes] = {}, w_[kLanes] = {};
  std::vector<double> g_prev_, g_;
};

// ---------------------------------------------------------------- driver

struct Plan {
  ProblemKind problem = ProblemKind::value;
  int64_t starts = 0, paths = 0, block = 64;
  int horizons = 0;
  int steps = 0;                  // longest horizon in Euler steps
  std::vector<int> slot_at_step;  // grid slot recorded after each step, or −1
};

// After a distributed run every rank holds the moments of its own units
// (unit t belongs to rank t mod N). Gathers all of them, and the done flags
// and counters, onto every rank. A pure copy of the values: the merge order
// stays that of a single process.
void exchange_units(Communicator& comm, std::vector<Moments>& chunk, std::vector<uint8_t>& done, int H,
                    std::atomic<int64_t>& normals, std::atomic<int64_t>& done_paths) {
  const int64_t tasks = int64_t(done.size()), world = comm.size(), rank = comm.rank();
  const size_t per_unit = 1 + size_t(H) * 4;
  const size_t n = 2 + size_t((tasks + world - 1) / world) * per_unit;
  std::vector<double> buf(n, 0.0);
  buf[0] = double(normals.load());
  buf[1] = double(done_paths.load());
  for (int64_t t = rank, j = 0; t < tasks; t += world, ++j) {
    double* o = buf.data() + 2 + size_t(j) * per_unit;
    o[0] = done[size_t(t)];
    for (int h = 0; h < H; ++h) {
      const Moments& m = chunk[size_t(t * H + h)];
      o[1 + 4 * h] = m.shift, o[2 + 4 * h] = m.mean, o[3 + 4 * h] = m.m2, o[4 + 4 * h] = double(m.n);
    }
  }
  const std::vector<double> all = comm.allgather(buf.data(), n);
  int64_t nn = 0, np = 0;
  for (int64_t r = 0; r < world; ++r) {
    nn += int64_t(all[size_t(r) * n]);
    np += int64_t(all[size_t(r) * n + 1]);
  }
  normals = nn;
  done_paths = np;
  for (int64_t t = 0; t < tasks; ++t) {
    const double* o = all.data() + size_t(t % world) * n + 2 + size_t(t / world) * per_unit;
    done[size_t(t)] = uint8_t(o[0]);
    for (int h = 0; h < H; ++h)
      chunk[size_t(t * H + h)] = {o[1 + 4 * h], o[2 + 4 * h], o[3 + 4 * h], int64_t(o[4 + 4 * h])};
  }
}

// (start, rng, rec[horizons × kLanes], scratch) -> simulates kLanes paths.
// `scratch` belongs to the calling task and is reused across its sub-blocks,
// so the large full-dimensional state is not reallocated per sub-block.
using LaneKernel = std::function<void(int64_t, NormalStream&, double*, std::vector<double>&)>;
// (start, rng, sub-blocks, rec[sub-blocks × horizons × kLanes], scratch) ->
// simulates a whole block of sub-blocks × kLanes paths at once: batched
// dynamics (a problem module's calls) whose cost is per call, not per path.
using BlockKernel = std::function<void(int64_t, NormalStream&, int64_t, double*, std::vector<double>&)>;

std::vector<Moments> run_plan(const Plan& plan, const LaneKernel& kernel, const RunContext& ctx,
                              const std::string& label, SamplerSummary& sum, const SamplerControl& control,
                              const double dt, const BlockKernel* block_kernel = nullptr) {
  Stopwatch clock;
  const bool log_space = plan.problem == ProblemKind::value;
  const int64_t nb = (plan.paths + plan.block - 1) / plan.block;
  const int64_t cps = std::min(nb, kMaxChunksPerStart);
  const int64_t tasks = plan.starts * cps;
  const int H = plan.horizons;
  std::vector<Moments> chunk(size_t(tasks * H));
  std::vector<uint8_t> done(size_t(tasks), 0);
  if (const SamplerState* r = control.resume) {
    if (r->units != tasks || r->horizons != H || r->done.size() != size_t(tasks) ||
        r->moments.size() != size_t(tasks * H) * 4)
      throw InputError("--resume: the saved sampler state (" + std::to_string(r->units) + " units x " +
                       std::to_string(r->horizons) + " horizons) does not fit this run (" + std::to_string(tasks) +
                       " x " + std::to_string(H) + ")");
    for (int64_t t = 0; t < tasks; ++t) {
      if (!r->done[size_t(t)]) continue;
      done[size_t(t)] = 1;
      for (int h = 0; h < H; ++h) {
        const double* m = r->moments.data() + size_t(t * H + h) * 4;
        chunk[size_t(t * H + h)] = {m[0], m[1], m[2], int64_t(m[3])};
      }
    }
  }
  std::atomic<int64_t> normals{0}, done_paths{0};
  std::mutex progress_mutex;
  Progress progress(label, plan.starts * plan.paths, "paths", *ctx.log, 1.0, ctx.progress);

  // A distributed run: rank r runs the units r, r + N, r + 2N, ... (every
  // unit keeps its own Philox stream), then the ranks exchange their units'
  // moments and merge all of them in the same fixed order below, so the
  // dataset is bit-identical to the single-process one.
  const int64_t world = ctx.world_size(), rank = ctx.rank();
  const int64_t mine = tasks > rank ? (tasks - rank + world - 1) / world : 0;
  parallel_for(mine, ctx.threads, [&](int64_t i) {
    const int64_t task = rank + i * world;
    if (done[size_t(task)]) return;  // finished before a resume
    const int64_t s = task / cps, c = task % cps;
    const int64_t b0 = c * nb / cps, b1 = (c + 1) * nb / cps;
    std::vector<double> rec(size_t(H) * kLanes), scratch;
    std::vector<Moments> mine(static_cast<size_t>(H));
    int64_t task_paths = 0, task_normals = 0;
    for (int64_t b = b0; b < b1; ++b) {
      if (ctx.interrupted()) return;  // the unit is dropped whole; a resume redoes it
      NormalStream rng(ctx.seed, streams::sampler_unit(uint64_t(s), uint64_t(b)));
      const int64_t in_block = std::min(plan.block, plan.paths - b * plan.block);
      const int64_t subs = (in_block + kLanes - 1) / kLanes;
      if (block_kernel) {
        rec.resize(size_t(subs * H) * kLanes);
        try {
          (*block_kernel)(s, rng, subs, rec.data(), scratch);
        } catch (const NonFinite& e) {
          std::ostringstream m;
          m << "simulate: non-finite value at Euler step " << e.step << " (time " << show_num(e.step * dt)
            << " into the path, dt_sim = " << show_num(dt) << ") of start point " << s << ", path block " << b
            << ": " << e.what << ". The SDE (or its cost) overflows: reduce simulate.dt_sim, or check the problem module";
          throw RuntimeFailure(m.str());
        }
      }
      for (int64_t sub = 0; sub < in_block; sub += kLanes) {
        const int valid = int(std::min<int64_t>(kLanes, in_block - sub));
        if (block_kernel) {
          const double* r = rec.data() + size_t(sub / kLanes * H) * kLanes;
          for (int h = 0; h < H; ++h) merge(mine[size_t(h)], block_moments(r + h * kLanes, valid, log_space), log_space);
          continue;
        }
        try {
          kernel(s, rng, rec.data(), scratch);
        } catch (const NonFinite& e) {
          std::ostringstream m;
          m << "simulate: non-finite value at Euler step " << e.step << " (time " << show_num(e.step * dt)
            << " into the path, dt_sim = " << show_num(dt) << ") of start point " << s << ", path block " << b
            << ", paths " << b * plan.block + sub << ".." << b * plan.block + sub + kLanes - 1 << ": " << e.what
            << ". The SDE (or its cost) overflows: reduce simulate.dt_sim, or check system.drift and cost";
          throw RuntimeFailure(m.str());
        }
        for (int h = 0; h < H; ++h)
          merge(mine[size_t(h)], block_moments(rec.data() + h * kLanes, valid, log_space), log_space);
      }
      task_paths += in_block;
      task_normals += int64_t(rng.drawn());
    }
    for (int h = 0; h < H; ++h) chunk[size_t(task * H + h)] = mine[size_t(h)];
    done[size_t(task)] = 1;
    normals += task_normals;
    const int64_t d = done_paths += task_paths;
    if (ctx.progress) {
      std::lock_guard<std::mutex> lock(progress_mutex);
      char buf[64];
      std::snprintf(buf, sizeof buf, "%.3g normals/s", double(normals.load()) / std::max(1e-9, clock.seconds()));
      progress.update(d, buf);
    }
  });

  if (world > 1) exchange_units(*ctx.comm, chunk, done, H, normals, done_paths);
  int64_t units_done = 0;
  for (auto d : done) units_done += d;
  std::vector<Moments> out(size_t(plan.starts * H));
  for (int64_t s = 0; s < plan.starts; ++s)
    for (int64_t c = 0; c < cps; ++c) {
      if (!done[size_t(s * cps + c)]) continue;
      for (int h = 0; h < H; ++h) merge(out[size_t(s * H + h)], chunk[size_t((s * cps + c) * H + h)], log_space);
    }
  if (control.state) {
    SamplerState& st = *control.state;
    st.units = tasks;
    st.horizons = H;
    st.done = done;
    st.moments.assign(size_t(tasks * H) * 4, 0.0);
    for (int64_t t = 0; t < tasks; ++t)
      for (int h = 0; h < H; ++h) {
        const Moments& m = chunk[size_t(t * H + h)];
        double* o = st.moments.data() + size_t(t * H + h) * 4;
        o[0] = m.shift, o[1] = m.mean, o[2] = m.m2, o[3] = double(m.n);
      }
  }

  sum.wall_s = clock.seconds();
  sum.starts = plan.starts;
  sum.paths_per_start = plan.paths;
  sum.paths = plan.starts * plan.paths;
  sum.blocks = plan.starts * nb;
  sum.steps = plan.steps;
  sum.normals = normals.load();
  sum.horizons = H;
  sum.threads = ctx.threads;
  sum.ranks = int(world);
  sum.seed = ctx.seed;
  sum.units = tasks;
  sum.units_done = units_done;
  sum.interrupted = units_done < tasks ? std::max(1, ctx.interrupted()) : 0;
  sum.paths_per_s = double(done_paths.load()) / std::max(1e-12, sum.wall_s);
  sum.normals_per_s = double(sum.normals) / std::max(1e-12, sum.wall_s);
  if (ctx.progress && !sum.interrupted) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.3g normals/s", sum.normals_per_s);
    progress.finish(buf);
  }
  return out;
}

Plan make_plan(ProblemKind problem, double T, const std::vector<double>& t_grid, const SimulateOptions& opt,
               int64_t starts) {
  if (opt.paths < 2)
    throw_input("simulate.paths", "expected at least 2 paths per start point (for a standard error), got " +
                                      std::to_string(opt.paths));
  if (opt.block < 1) throw_input("simulate.block", "expected at least 1 path per block, got " + std::to_string(opt.block));
  if (!(opt.dt_sim > 0) || !std::isfinite(opt.dt_sim))
    throw_input("simulate.dt_sim", "expected a positive step, got " + show_num(opt.dt_sim));
  if (t_grid.empty()) throw_input("grid.t", "expected at least one time");
  if (starts < 1) throw_input("simulate", "no start points");
  if (starts >= (int64_t(1) << 31)) throw_input("simulate", "too many start points");
  Plan p;
  p.problem = problem;
  p.starts = starts;
  p.paths = opt.paths;
  p.block = opt.block;
  p.horizons = int(t_grid.size());
  const auto h = horizons_for(problem, T, t_grid);
  std::vector<int> steps(h.size());
  for (size_t j = 0; j < h.size(); ++j) {
    if (h[j] < -1e-12)
      throw_input("grid.t[" + std::to_string(j) + "]",
                  "time " + show_num(t_grid[j]) + " gives a negative horizon " + show_num(h[j]));
    const double q = h[j] / opt.dt_sim;
    const double qr = std::round(q);
    if (std::abs(q - qr) > 1e-6 * std::max(1.0, q))
      throw_input("simulate.dt_sim", "dt_sim = " + show_num(opt.dt_sim) + " does not divide the horizon " +
                                         show_num(h[j]) + " of grid time t = " + show_num(t_grid[j]));
    if (qr > 1e9) throw_input("simulate.dt_sim", "more than 1e9 steps per path");
    steps[j] = int(qr);
    p.steps = std::max(p.steps, steps[j]);
  }
  p.slot_at_step.assign(size_t(p.steps) + 1, -1);
  for (size_t j = 0; j < steps.size(); ++j) {
    if (p.slot_at_step[size_t(steps[j])] >= 0)
      throw_input("grid.t", "two grid times share the horizon " + show_num(h[j]));
    p.slot_at_step[size_t(steps[j])] = int(j);
  }
  return p;
}

Dataset make_dataset(ProblemKind problem, int k, const std::vector<Eigen::VectorXd>& xi0,
                     const std::vector<double>& t_grid, const std::vector<double>& horizons,
                     const std::vector<Moments>& m, const SimulateOptions& opt, const SamplerSummary& sum) {
  Dataset d;
  d.k = k;
  d.problem = problem;
  const size_t H = t_grid.size();
  d.rows.reserve(xi0.size() * H);
  for (size_t s = 0; s < xi0.size(); ++s)
    for (size_t j = 0; j < H; ++j) {
      if (m[s * H + j].n < 2) continue;  // an interrupted run: this start point has not run (enough) yet
      DataRow row;
      row.xi.assign(xi0[s].data(), xi0[s].data() + xi0[s].size());
      row.t = t_grid[j];
      row.horizon = horizons[j];
      fill_row(row, m[s * H + j], problem);
      d.rows.push_back(std::move(row));
    }
  d.meta = {{"sampler", sum.sampler},
            {"estimator", sum.estimator},
            {"quantity", problem == ProblemKind::safety ? "F" : enum_name(opt.output)},
            {"seed", sum.seed},
            {"dt_sim", opt.dt_sim},
            {"paths", opt.paths},
            {"block", opt.block},
            {"quadrature", enum_name(opt.quadrature)},
            {"bridge", problem == ProblemKind::safety && opt.bridge},
            {"rng", "philox4x32-10, stream = start << 32 | block"},
            {"wall_s", sum.wall_s}};
  return d;
}

std::string estimator_name(ProblemKind problem, const SimulateOptions& opt) {
  if (problem == ProblemKind::value) return "path_integral";
  return opt.bridge ? "survival_bridge" : "survival_discrete";
}

// α(ξ) or α·β(ξ) of one feature over the lanes.
PIRL_INLINE void eval_fit(const reduction::Fit1D& f, const double* x, double* y) {
  using K = reduction::Fit1D::Kind;
  if (f.kind == K::constant) {
    for (int l = 0; l < kLanes; ++l) y[l] = f.value;
  } else if (f.kind == K::affine) {
    for (int l = 0; l < kLanes; ++l) y[l] = f.slope * x[l] + f.intercept;
  } else {
    for (int l = 0; l < kLanes; ++l) y[l] = f(x[l]);
  }
}

// ---------------------------------------------------------------- full-dimensional kernels

struct FullFast {
  int n = 0, k = 0;
  const int* rp = nullptr;  // CSR of A
  const int* ci = nullptr;
  const double* av = nullptr;
  const double* sd = nullptr;  // σ_i √dt
  double dt = 0.0;
  const int* fp = nullptr;  // column view of W: for state i, (feature, weight) pairs
  const int* fi = nullptr;
  const double* fv = nullptr;
};

// One Euler step of a linear SDE with diagonal noise for kLanes paths, with
// the linear features of the new state accumulated in the same pass:
//   X'_i = X_i + dt (A X)_i + σ_i √dt z_i,   ξ_f = Σ_i W_fi X'_i.
PIRL_CLONES void euler_step_linear(const FullFast& s, const double* X, double* Xn, double* xi, double* zbuf,
                                   NormalStream* rng) {
  for (int q = 0; q < s.k * kLanes; ++q) xi[q] = 0.0;
  for (int r0 = 0; r0 < s.n; r0 += kRowChunk) {
    const int rows = std::min(kRowChunk, s.n - r0);
    rng->fill(zbuf, size_t(rows) * kLanes);
    for (int i = r0; i < r0 + rows; ++i) {
      double acc[kLanes];
      for (int l = 0; l < kLanes; ++l) acc[l] = 0.0;
      for (int e = s.rp[i]; e < s.rp[i + 1]; ++e) {
        const double a = s.av[e];
        const double* xj = X + size_t(s.ci[e]) * kLanes;
        for (int l = 0; l < kLanes; ++l) acc[l] += a * xj[l];
      }
      const double* z = zbuf + size_t(i - r0) * kLanes;
      const double* x = X + size_t(i) * kLanes;
      double* out = Xn + size_t(i) * kLanes;
      const double sdi = s.sd[i], dt = s.dt;
      for (int l = 0; l < kLanes; ++l) out[l] = x[l] + dt * acc[l] + sdi * z[l];
      for (int f = s.fp[i]; f < s.fp[i + 1]; ++f) {
        const double w = s.fv[f];
        double* q = xi + size_t(s.fi[f]) * kLanes;
        for (int l = 0; l < kLanes; ++l) q[l] += w * out[l];
      }
    }
  }
}

// Bridge variance of each barrier piece j of a full-dimensional run,
// |σᵀ Wᵀ C_jᵀ|², exact for linear features (zeros without the bridge).
std::vector<double> full_bridge_variance(const systems::Sde& sde, const systems::FeatureMap::Csr* W,
                                         const CostLanes& cost, ProblemKind problem, const SimulateOptions& opt) {
  const int J = cost.pieces();
  std::vector<double> nu(size_t(std::max(J, 1)), 0.0);
  if (problem != ProblemKind::safety || !opt.bridge) return nu;
  if (!W)
    throw_input("simulate.bridge", "the Brownian-bridge correction of a full-dimensional run needs linear "
                                   "features; set simulate.bridge = false or use mode \"reduced\"");
  for (int j = 0; j < J; ++j) {
    Eigen::VectorXd v = W->transpose() * cost.C().row(j).transpose();
    nu[size_t(j)] = sde.sigma().apply_transpose(v).squaredNorm();
  }
  return nu;
}

// Full-dimensional paths of a problem module's dynamics or cost, a block of
// `subs` sub-blocks at a time: one batched call per block and step (state
// row-major B×n, features and costs feature-major B lanes).
void full_module_block(const systems::Sde& sde, const systems::FeatureMap& features, const systems::FeatureCost& fcost,
                       const CostLanes& cost, ProblemKind problem, const SimulateOptions& opt, const Plan& plan,
                       const std::vector<double>& nu, const Eigen::VectorXd& x0, NormalStream& rng, int64_t subs,
                       double* rec, std::vector<double>& scratch) {
  const int n = sde.dim(), m = sde.noise_dim(), k = features.output_dim();
  const double dt = opt.dt_sim;
  const int64_t B = subs * kLanes;
  scratch.resize(size_t(B) * size_t(2 * n + m + 2 * k + 1));
  double* X = scratch.data();
  double* Xn = X + B * n;
  double* Z = Xn + B * n;
  double* P = Z + B * m;      // B×k row-major
  double* XI = P + B * k;     // k×B feature-major
  double* R = XI + B * k;     // B
  for (int64_t b = 0; b < B; ++b) std::copy(x0.data(), x0.data() + n, X + b * n);
  std::vector<Functional> fns;
  fns.reserve(size_t(subs));
  for (int64_t q = 0; q < subs; ++q) fns.emplace_back(problem, cost, opt, plan.slot_at_step, nu, dt);
  std::vector<double> xs(size_t(k) * kLanes);
  auto features_and_cost = [&]() {
    features.value_rows(X, B, P);
    for (int64_t b = 0; b < B; ++b)
      for (int i = 0; i < k; ++i) XI[i * B + b] = P[b * k + i];
    if (fcost.module_running()) fcost.running_lanes(XI, int(B), R);
  };
  auto sub_features = [&](int64_t q) {
    for (int i = 0; i < k; ++i) std::copy(XI + i * B + q * kLanes, XI + i * B + (q + 1) * kLanes, xs.data() + i * kLanes);
    return xs.data();
  };
  features_and_cost();
  for (int64_t q = 0; q < subs; ++q)
    fns[size_t(q)].start(sub_features(q), rec + q * plan.horizons * kLanes,
                         fcost.module_running() ? R + q * kLanes : nullptr);
  for (int step = 1; step <= plan.steps; ++step) {
    rng.fill(Z, size_t(B) * m);
    sde.euler_rows(X, Z, B, dt, Xn);
    std::swap(X, Xn);
    features_and_cost();
    for (int64_t q = 0; q < subs; ++q)
      fns[size_t(q)].advance(step, sub_features(q), rec + q * plan.horizons * kLanes, nullptr,
                             fcost.module_running() ? R + q * kLanes : nullptr);
  }
  }


// The reduced ξ-paths of simulate_reduced: the Euler step of a sub-block of
// kLanes paths, the lane kernel (one sub-block at a time), and the block
// kernel of a problem module's cost.
struct ReducedPaths {
  const reduction::ReducedModel& model;
  ProblemKind problem;
  const SimulateOptions& opt;
  const Plan& plan;
  const CostLanes& cost;
  const std::vector<double>& nu;  // constant bridge variance per barrier piece
  int k, J;
  double dt, sqdt;
  bool need_nu;                   // per-lane bridge variance (a state-dependent α)
  static constexpr int kStepsPerFill = 16;

  // One Euler step of the k features of kLanes paths (xi: k×kLanes, zs the
  // step's normals); adds Σ_j C_ji² α_i to nu_lane when add_nu.
  void step_lanes(double* xi, const double* zs, double* nu_lane, bool add_nu) const {
    double a[kLanes], d[kLanes];
    for (int i = 0; i < k; ++i) {
      const auto& f = model.features[size_t(i)];
      double* x = xi + i * kLanes;
      eval_fit(f.alpha, x, a);
      eval_fit(f.drift, x, d);
      if (add_nu)
        for (int j = 0; j < J; ++j)
          for (int l = 0; l < kLanes; ++l)
            nu_lane[size_t(j * kLanes + l)] += cost.C()(j, i) * cost.C()(j, i) * std::max(0.0, a[l]);
      if (f.alpha.kind == reduction::Fit1D::Kind::constant) {
        const double sd = std::sqrt(std::max(0.0, f.alpha.value)) * sqdt;
        for (int l = 0; l < kLanes; ++l) x[l] += d[l] * dt + sd * zs[i * kLanes + l];
      } else {
        for (int l = 0; l < kLanes; ++l) x[l] += d[l] * dt + std::sqrt(std::max(0.0, a[l]) * dt) * zs[i * kLanes + l];
      }
      // A natural boundary of the feature (ξ = ‖x‖² ≥ 0): an Euler step
      // that overshoots it is reflected back (the reflected Euler scheme),
      // so paths stay in the feature's range.
      if (std::isfinite(f.lower))
        for (int l = 0; l < kLanes; ++l) x[l] = x[l] < f.lower ? 2.0 * f.lower - x[l] : x[l];
      if (std::isfinite(f.upper))
        for (int l = 0; l < kLanes; ++l) x[l] = x[l] > f.upper ? 2.0 * f.upper - x[l] : x[l];
    }
  }

  // kLanes paths from xi0, one sub-block at a time.
  void lanes(const Eigen::VectorXd& xi0, NormalStream& rng, double* rec, std::vector<double>& scratch) const {
    const size_t nxi = size_t(k) * kLanes, nz = nxi * kStepsPerFill, nnu = size_t(std::max(J, 1)) * kLanes;
    scratch.resize(nxi + nz + nnu);
    double* xi = scratch.data();
    double* z = xi + nxi;
    double* nu_lane = z + nz;
    for (int i = 0; i < k; ++i)
      for (int l = 0; l < kLanes; ++l) xi[size_t(i * kLanes + l)] = xi0[i];
    Functional fn(problem, cost, opt, plan.slot_at_step, nu, dt);
    fn.start(xi, rec);
    int zpos = kStepsPerFill;
    for (int step = 1; step <= plan.steps; ++step) {
      if (zpos == kStepsPerFill) {
        const int m = std::min(kStepsPerFill, plan.steps - step + 1);
        rng.fill(z, size_t(m) * k * kLanes);
        zpos = 0;
      }
      const double* zs = z + size_t(zpos) * k * kLanes;
      ++zpos;
      if (need_nu) std::fill(nu_lane, nu_lane + nnu, 0.0);
      step_lanes(xi, zs, nu_lane, need_nu);
      fn.advance(step, xi, rec, need_nu ? nu_lane : nullptr);
    }
  }

  // A problem module's r(ξ) or barrier: the block's sub-blocks advance in
  // lockstep and the module is called once per block and step, on all its
  // paths (feature-major, B lanes), instead of once per sub-block. Each
  // sub-block draws its normals where the lane kernel's would (a stream
  // ahead by the sub-blocks before it, filled in the same chunks), so the
  // paths are the lane kernel's, bit for bit.
  void block(const Eigen::VectorXd& xi0, NormalStream& rng, int64_t subs, double* rec, std::vector<double>& scratch) const {
    const bool module_barrier = problem == ProblemKind::safety && opt.bridge;
    const int64_t B = subs * kLanes;
    const size_t nsub = size_t(k) * kLanes;
    scratch.resize(size_t(B) * size_t(4 * k + 3) + size_t(B) * k * kStepsPerFill);
    double* XS = scratch.data();          // subs × (k×kLanes): each sub-block's lanes
    double* Z = XS + B * k;               // subs × (kStepsPerFill × k×kLanes): each sub-block's normals
    double* F = Z + B * k * kStepsPerFill;  // k×B feature-major
    double* FP = F + B * k;               // ξ + ε e_i (bridge of a module barrier)
    double* FM = FP + B * k;              // ξ − ε e_i
    double* R = FM + B * k;               // B: r(ξ) or b(ξ)
    double* NU = R + B;                   // B: the bridge variance
    double* G = NU + B;                   // B: scratch
    for (int64_t q = 0; q < subs; ++q)
      for (int i = 0; i < k; ++i)
        for (int l = 0; l < kLanes; ++l) XS[size_t(q) * nsub + size_t(i * kLanes + l)] = xi0[i];
    auto gather = [&](double* out) {
      for (int64_t q = 0; q < subs; ++q)
        for (int i = 0; i < k; ++i)
          std::copy(XS + size_t(q) * nsub + size_t(i) * kLanes, XS + size_t(q) * nsub + size_t(i + 1) * kLanes,
                    out + i * B + q * kLanes);
    };
    // ν = Σ_i (∂_i b)² α_i at the step's start, ∂_i b by central differences.
    auto bridge_nu = [&]() {
      std::fill(NU, NU + B, 0.0);
      for (int i = 0; i < k; ++i) {
        std::copy(F, F + B * k, FP);
        std::copy(F, F + B * k, FM);
        for (int64_t b = 0; b < B; ++b) {
          const double e = 1e-6 * (1.0 + std::abs(F[i * B + b]));
          FP[i * B + b] += e;
          FM[i * B + b] -= e;
        }
        model.cost.running_lanes(FP, int(B), R);
        model.cost.running_lanes(FM, int(B), G);
        const auto& alpha = model.features[size_t(i)].alpha;
        for (int64_t b = 0; b < B; ++b) {
          const double e = FP[i * B + b] - F[i * B + b], g = (R[b] - G[b]) / (2.0 * e);
          NU[b] += g * g * std::max(0.0, alpha(F[i * B + b]));
        }
      }
    };
    std::vector<Functional> fns;
    fns.reserve(size_t(subs));
    for (int64_t q = 0; q < subs; ++q) fns.emplace_back(problem, cost, opt, plan.slot_at_step, nu, dt);
    gather(F);
    model.cost.running_lanes(F, int(B), R);
    for (int64_t q = 0; q < subs; ++q)
      fns[size_t(q)].start(XS + size_t(q) * nsub, rec + q * plan.horizons * kLanes, R + q * kLanes);
    std::vector<double> nu_sub(kLanes);
    // The lane kernel's draws of one sub-block: chunks of kStepsPerFill steps.
    uint64_t per_sub = 0;
    for (int st = 1; st <= plan.steps; st += kStepsPerFill)
      per_sub += normal_blocks_for(size_t(std::min(kStepsPerFill, plan.steps - st + 1)) * nsub);
    std::vector<NormalStream> streams;
    for (int64_t q = 0; q < subs; ++q) streams.push_back(rng.ahead(uint64_t(q) * per_sub));
    const size_t zsub = nsub * kStepsPerFill;
    int zpos = kStepsPerFill;
    for (int step = 1; step <= plan.steps; ++step) {
      if (module_barrier) bridge_nu();  // F holds ξ at the step's start
      if (zpos == kStepsPerFill) {
        const int m = std::min(kStepsPerFill, plan.steps - step + 1);
        for (int64_t q = 0; q < subs; ++q) streams[size_t(q)].fill(Z + size_t(q) * zsub, size_t(m) * nsub);
        zpos = 0;
      }
      for (int64_t q = 0; q < subs; ++q)
        step_lanes(XS + size_t(q) * nsub, Z + size_t(q) * zsub + size_t(zpos) * nsub, nullptr, false);
      ++zpos;
      gather(F);
      model.cost.running_lanes(F, int(B), R);
      for (int64_t q = 0; q < subs; ++q) {
        if (module_barrier) std::copy(NU + q * kLanes, NU + (q + 1) * kLanes, nu_sub.begin());
        fns[size_t(q)].advance(step, XS + size_t(q) * nsub, rec + q * plan.horizons * kLanes,
                               module_barrier ? nu_sub.data() : nullptr, R + q * kLanes);
      }
    }
    uint64_t drawn = 0;
    for (const auto& st : streams) drawn += st.drawn();
    rng.skip(uint64_t(subs) * per_sub, drawn);
  }
};

}  // namespace

std::vector<double> horizons_for(ProblemKind problem, double T, const std::vector<double>& t_grid) {
  std::vector<double> h(t_grid.size());
  for (size_t j = 0; j < t_grid.size(); ++j) h[j] = problem == ProblemKind::value ? T - t_grid[j] : t_grid[j];
  return h;
}

Dataset simulate_reduced(const reduction::ReducedModel& model, ProblemKind problem, double T,
                         const std::vector<Eigen::VectorXd>& xi_starts, const std::vector<double>& t_grid,
                         const SimulateOptions& opt, const RunContext& ctx, SamplerSummary* summary,
                         const SamplerControl& control) {
  const int k = model.k();
  if (k < 1) throw_input("features", "the reduced model has no features");
  for (size_t s = 0; s < xi_starts.size(); ++s)
    if (xi_starts[s].size() != k)
      throw_input("xi_starts[" + std::to_string(s) + "]", "expected " + std::to_string(k) +
                                                              " features, got " + std::to_string(xi_starts[s].size()));
  CostLanes cost(model.cost);
  if (cost.k() != k)
    throw_input("cost", "the cost is defined on " + std::to_string(cost.k()) + " features, the model has " +
                            std::to_string(k));
  Plan plan = make_plan(problem, T, t_grid, opt, int64_t(xi_starts.size()));
  const double dt = opt.dt_sim, sqdt = std::sqrt(dt);
  const int J = cost.pieces();

  // Bridge variance of piece j: Σ_i C_ji² α_i(ξ_i) (independent features).
  bool alpha_const = true;
  for (const auto& f : model.features) alpha_const &= f.alpha.kind == reduction::Fit1D::Kind::constant;
  std::vector<double> nu(size_t(std::max(J, 1)), 0.0);
  for (int j = 0; j < J; ++j)
    for (int i = 0; i < k; ++i) nu[size_t(j)] += cost.C()(j, i) * cost.C()(j, i) * std::max(0.0, model.features[size_t(i)].alpha(0.0));

  const bool module_cost = model.cost.module_running();
  const ReducedPaths paths{model, problem, opt, plan, cost, nu, k, J, dt, sqdt,
                           problem == ProblemKind::safety && opt.bridge && !alpha_const};
  LaneKernel kernel = [&](int64_t s, NormalStream& rng, double* rec, std::vector<double>& scratch) {
    paths.lanes(xi_starts[size_t(s)], rng, rec, scratch);
  };
  BlockKernel block_kernel = [&](int64_t s, NormalStream& rng, int64_t subs, double* rec, std::vector<double>& scratch) {
    paths.block(xi_starts[size_t(s)], rng, subs, rec, scratch);
  };

  SamplerSummary sum;
  sum.sampler = "reduced";
  sum.estimator = estimator_name(problem, opt);
  sum.dt_sim = dt;
  auto m = run_plan(plan, kernel, ctx, "simulate reduced", sum, control, dt, module_cost ? &block_kernel : nullptr);
  if (sum.interrupted && !control.state)
    throw Interrupted(ctx.interrupted(), "simulate (reduced): interrupted by " + signal_name(ctx.interrupted()) + " after " +
                                             std::to_string(sum.units_done) + " of " + std::to_string(sum.units) +
                                             " work units; nothing was saved");
  Dataset out = make_dataset(problem, k, xi_starts, t_grid, horizons_for(problem, T, t_grid), m, opt, sum);
  if (summary) *summary = sum;
  return out;
}

Dataset simulate_full(const systems::Sde& sde, const systems::FeatureMap& features, const systems::FeatureCost& fcost,
                      ProblemKind problem, double T, const std::vector<Eigen::VectorXd>& x_starts,
                      const std::vector<double>& t_grid, const SimulateOptions& opt, const RunContext& ctx,
                      SamplerSummary* summary, const SamplerControl& control) {
  const int n = sde.dim(), k = features.output_dim();
  if (features.input_dim() != n)
    throw_input("features", "the features take " + std::to_string(features.input_dim()) +
                                "-dimensional states, the system has n = " + std::to_string(n));
  for (size_t s = 0; s < x_starts.size(); ++s)
    if (x_starts[s].size() != n)
      throw_input("simulate.states[" + std::to_string(s) + "]",
                  "expected " + std::to_string(n) + " entries, got " + std::to_string(x_starts[s].size()));
  CostLanes cost(fcost);
  if (cost.k() != k)
    throw_input("cost", "the cost is defined on " + std::to_string(cost.k()) + " features, the features give " +
                            std::to_string(k));
  Plan plan = make_plan(problem, T, t_grid, opt, int64_t(x_starts.size()));
  const double dt = opt.dt_sim, sqdt = std::sqrt(dt);
  const auto* W = features.linear_weights();
  const auto& sig = sde.sigma();
  const bool diag_noise =
      sig.kind() == systems::DiffusionSpec::Kind::scalar || sig.kind() == systems::DiffusionSpec::Kind::diagonal;
  const int m = sde.noise_dim();

  const std::vector<double> nu = full_bridge_variance(sde, W, cost, problem, opt);

  // Fast path data: CSR of A, σ_i √dt, and W by columns.
  std::vector<int> rp, ci, fp(size_t(n) + 1, 0), fi;
  std::vector<double> av, sd(size_t(n), 0.0), fv;
  if (sde.is_linear()) {
    const auto& a = sde.A().csr();
    rp.assign(a.outerIndexPtr(), a.outerIndexPtr() + n + 1);
    ci.assign(a.innerIndexPtr(), a.innerIndexPtr() + a.nonZeros());
    av.assign(a.valuePtr(), a.valuePtr() + a.nonZeros());
  }
  if (diag_noise)
    for (int i = 0; i < n; ++i) sd[size_t(i)] = sig.diagonal()[i] * sqdt;
  Eigen::MatrixXd sigma_dense = diag_noise || sig.state_dependent() ? Eigen::MatrixXd() : sig.matrix();
  if (W) {
    Eigen::SparseMatrix<double> Wc = *W;  // column-major: state i -> features
    Wc.makeCompressed();
    for (int i = 0; i < n; ++i) {
      for (Eigen::SparseMatrix<double>::InnerIterator it(Wc, i); it; ++it) {
        fi.push_back(int(it.row()));
        fv.push_back(it.value());
      }
      fp[size_t(i) + 1] = int(fi.size());
    }
  }
  FullFast ff{n, k, rp.data(), ci.data(), av.data(), sd.data(), dt, fp.data(), fi.data(), fv.data()};
  const bool fast = sde.is_linear() && diag_noise && W;

  LaneKernel kernel = [&](int64_t s, NormalStream& rng, double* rec, std::vector<double>& scratch) {
    const size_t nx = size_t(n) * kLanes, nxi = size_t(k) * kLanes;
    const size_t nzb = size_t(fast ? kRowChunk : std::max(n, m)) * kLanes;
    scratch.resize(2 * nx + nxi + nzb);
    double* X = scratch.data();
    double* Xn = X + nx;
    double* xi = Xn + nx;
    double* zbuf = xi + nxi;
    const Eigen::VectorXd& x0 = x_starts[size_t(s)];
    for (int i = 0; i < n; ++i)
      for (int l = 0; l < kLanes; ++l) X[size_t(i) * kLanes + l] = x0[i];
    Eigen::VectorXd p0 = features.value(x0);
    for (int i = 0; i < k; ++i)
      for (int l = 0; l < kLanes; ++l) xi[size_t(i) * kLanes + l] = p0[i];
    Functional fn(problem, cost, opt, plan.slot_at_step, nu, dt);
    fn.start(xi, rec);
    Eigen::VectorXd xl(n);
    for (int step = 1; step <= plan.steps; ++step) {
      if (fast) {
        euler_step_linear(ff, X, Xn, xi, zbuf, &rng);
      } else {
        // General path: any drift kind, dense σ, nonlinear features.
        for (int i = 0; i < n; ++i) {
          double* out = Xn + size_t(i) * kLanes;
          const double* x = X + size_t(i) * kLanes;
          if (sde.is_linear()) {
            for (int l = 0; l < kLanes; ++l) out[l] = 0.0;
            for (int e = rp[size_t(i)]; e < rp[size_t(i) + 1]; ++e)
              for (int l = 0; l < kLanes; ++l) out[l] += av[size_t(e)] * X[size_t(ci[size_t(e)]) * kLanes + l];
          } else {
            for (int l = 0; l < kLanes; ++l) out[l] = -sde.theta() * x[l] * x[l] * x[l];
          }
          for (int l = 0; l < kLanes; ++l) out[l] = x[l] + dt * out[l];
        }
        if (diag_noise) {
          for (int r0 = 0; r0 < n; r0 += kRowChunk) {
            const int rows = std::min(kRowChunk, n - r0);
            rng.fill(zbuf, size_t(rows) * kLanes);
            for (int i = r0; i < r0 + rows; ++i)
              for (int l = 0; l < kLanes; ++l)
                Xn[size_t(i) * kLanes + l] += sd[size_t(i)] * zbuf[size_t(i - r0) * kLanes + l];
          }
        } else {
          rng.fill(zbuf, size_t(m) * kLanes);
          for (int i = 0; i < n; ++i)
            for (int j = 0; j < m; ++j) {
              const double c = sigma_dense(i, j) * sqdt;
              if (c == 0.0) continue;
              for (int l = 0; l < kLanes; ++l) Xn[size_t(i) * kLanes + l] += c * zbuf[size_t(j) * kLanes + l];
            }
        }
        if (W) {
          std::fill(xi, xi + nxi, 0.0);
          for (int i = 0; i < n; ++i)
            for (int f = fp[size_t(i)]; f < fp[size_t(i) + 1]; ++f)
              for (int l = 0; l < kLanes; ++l)
                xi[size_t(fi[size_t(f)]) * kLanes + l] += fv[size_t(f)] * Xn[size_t(i) * kLanes + l];
        } else {
          for (int l = 0; l < kLanes; ++l) {
            for (int i = 0; i < n; ++i) xl[i] = Xn[size_t(i) * kLanes + l];
            Eigen::VectorXd p = features.value(xl);
            for (int i = 0; i < k; ++i) xi[size_t(i) * kLanes + l] = p[i];
          }
        }
      }
      std::swap(X, Xn);
      fn.advance(step, xi, rec);
    }
  };

  const bool module = sde.has_module() || fcost.module_running();
  BlockKernel block_kernel = [&](int64_t s, NormalStream& rng, int64_t subs, double* rec, std::vector<double>& scratch) {
    full_module_block(sde, features, fcost, cost, problem, opt, plan, nu, x_starts[size_t(s)], rng, subs, rec, scratch);
  };

  std::vector<Eigen::VectorXd> xi0;
  xi0.reserve(x_starts.size());
  for (const auto& x : x_starts) xi0.push_back(features.value(x));
  SamplerSummary sum;
  sum.sampler = "full";
  sum.estimator = estimator_name(problem, opt);
  sum.dt_sim = dt;
  auto mo = run_plan(plan, kernel, ctx, "simulate full", sum, control, dt, module ? &block_kernel : nullptr);
  if (sum.interrupted && !control.state)
    throw Interrupted(ctx.interrupted(), "simulate (full): interrupted by " + signal_name(ctx.interrupted()) + " after " +
                                             std::to_string(sum.units_done) + " of " + std::to_string(sum.units) +
                                             " work units; nothing was saved");
  Dataset out = make_dataset(problem, k, xi0, t_grid, horizons_for(problem, T, t_grid), mo, opt, sum);
  if (summary) *summary = sum;
  return out;
}

}  // namespace pirl::sampling
