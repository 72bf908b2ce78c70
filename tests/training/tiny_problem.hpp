// A one-feature LQ problem with a closed-form solution, small enough that
// a training run takes a fraction of a second: shared by the crash-safety and
// numerical-guard tests of the trainer.
#pragma once
#include <atomic>

#include "core/context.hpp"
#include "core/grid.hpp"
#include "pde/lq_closed_form.hpp"
#include "training/train.hpp"

namespace pirl::test::tiny {

using reduction::Fit1D;

inline const ScalarLq kLq{1.0, 1.0, 0.5, 0.5};
inline constexpr double kT = 1.0;

inline training::Domain domain(double cost_weight = kLq.r2) {
  training::Domain d;
  d.model.problem = reduction::ProblemKind::value;
  d.model.features = {{Fit1D::constant_fit(kLq.alpha), Fit1D::affine_fit(kLq.a, 0.0)}};
  systems::CostSpec c;
  c.kind = systems::CostSpec::Kind::quadratic;
  c.weights = Eigen::VectorXd::Constant(1, cost_weight);
  c.terminal_weights = Eigen::VectorXd::Constant(1, kLq.rT);
  d.model.cost = systems::FeatureCost(c);
  d.T = kT;
  d.xi_axes = {make_axis(0.5, 1.5, 0.25)};
  d.t_axis = make_axis(0.0, 1.0, 0.25);
  d.test_t = {0.25};
  return d;
}

inline sampling::Dataset data(const training::Domain& d) {
  sampling::Dataset ds;
  ds.k = 1;
  for (double t : d.t_axis)
    for (double x : d.xi_axes[0]) {
      sampling::DataRow r;
      r.xi = {x};
      r.t = t;
      r.horizon = kT - t;
      r.value = lq_phi({kLq}, {x}, t, kT);
      ds.rows.push_back(r);
    }
  return ds;
}

inline training::TrainOptions options() {
  training::TrainOptions o;
  o.hidden = {8, 8};
  o.interior_t = {0.5, 1.0};
  o.collocation = 64;
  o.adam_steps = 30;
  o.lbfgs_steps = 20;
  o.lbfgs_chunk = 5;
  o.checkpoint_every = 10;
  o.resample_every = 7;
  return o;
}

inline RunContext ctx(const std::atomic<int>* flag = nullptr) {
  RunContext c;
  c.seed = 11;
  c.progress = false;
  c.interrupt = flag;
  return c;
}

}  // namespace pirl::test::tiny
