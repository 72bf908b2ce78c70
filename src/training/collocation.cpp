#include "training/collocation.hpp"

#include <cmath>
#include <vector>

#include "core/rng.hpp"
#include "core/rng_streams.hpp"

namespace pirl::training {

namespace {

double radical_inverse(uint64_t i, uint64_t base) {
  double f = 1.0, r = 0.0;
  while (i > 0) {
    f /= double(base);
    r += f * double(i % base);
    i /= base;
  }
  return r;
}

}  // namespace

void collocation_points(const Domain& dom, const TrainOptions& o, uint64_t seed, int64_t epoch, Eigen::MatrixXd& X,
                        Eigen::VectorXd& T) {
  static const uint64_t primes[] = {2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47};
  const int k = dom.k(), d = k + 1;
  TORCH_CHECK(d <= 15, "collocation: at most 14 features");
  const int64_t n = o.collocation;
  auto [t_lo, t_hi] = pde_time_range(dom, o);
  RandomStream rs(seed, streams::kCollocation + uint64_t(epoch));
  std::vector<double> shift(static_cast<size_t>(d));
  for (auto& s : shift) s = rs.uniform();
  const bool uniform = o.sampler == CollocationSampler::random;
  X.resize(n, k);
  T.resize(n);
  for (int64_t i = 0; i < n; ++i) {
    for (int j = 0; j < d; ++j) {
      double u = uniform ? rs.uniform() : radical_inverse(uint64_t(i + 1), primes[j]) + shift[size_t(j)];
      u -= std::floor(u);  // Cranley–Patterson rotation of the Halton points
      if (j < k) {
        double lo = dom.xi_axes[size_t(j)].front(), hi = dom.xi_axes[size_t(j)].back();
        X(i, j) = lo + u * (hi - lo);
      } else {
        T(i) = t_lo + u * (t_hi - t_lo);
      }
    }
  }
}

CollocationSchedule::CollocationSchedule(const Domain& dom, const TrainOptions& o, uint64_t seed,
                                         const pde::FeaturePde& pde, const DataTensors& data,
                                         const torch::TensorOptions& dt, const Shard& shard, bool sharded)
    : dom_(dom), o_(o), seed_(seed), pde_(pde), data_(data), anchor_(pde.coefficients(data.X)), dt_(dt),
      shard_(shard), sharded_(sharded) {}

const PdePoints& CollocationSchedule::at(int64_t epoch) {
  if (epoch == epoch_) return points_;
  Eigen::MatrixXd Xc;
  Eigen::VectorXd Tc;
  collocation_points(dom_, o_, seed_, epoch, Xc, Tc);
  auto Xc_t = to_tensor(Xc, dt_);
  auto tc_t = torch::from_blob(Tc.data(), {Tc.size(), 1}, torch::kFloat64).clone().to(dt_.device(), dt_.dtype().toScalarType());
  if (sharded_) {
    Xc_t = Xc_t.narrow(0, shard_.lo, shard_.n);
    tc_t = tc_t.narrow(0, shard_.lo, shard_.n);
  }
  auto cc = pde_.coefficients(Xc_t);
  PdePoints& p = points_;
  p.collocation = Xc_t.size(0);
  p.first = sharded_ ? shard_.lo : 0;
  if (o_.anchors) {
    p.X = torch::cat({Xc_t, data_.X});
    p.t = torch::cat({tc_t, data_.t});
    p.c = {torch::cat({cc.alpha, anchor_.alpha}), torch::cat({cc.drift, anchor_.drift}), torch::cat({cc.r, anchor_.r})};
  } else {
    p.X = Xc_t, p.t = tc_t, p.c = cc;
  }
  epoch_ = epoch;
  return points_;
}

}  // namespace pirl::training
