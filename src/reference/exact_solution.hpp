// Exact ground truth in feature space: one interface over the Riccati
// solution (linear-quadratic value problems) and the finite-difference PDE
// solvers (everything else with k <= 2 coupled features, or any k when the
// problem separates into independent features).
//
// Conventions, the same as everywhere in pirl:
//   value problems:  φ(ξ, t) = exp(−V(ξ, t)) for t ∈ [0, T], terminal time T,
//                    horizon T − t;
//   safety problems: F(ξ, t) = P(ξ stays in the safe set {r ≥ 0} for a
//                    horizon t), t ∈ [0, T].
#pragma once
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Dense>

#include "reduction/reduced_model.hpp"
#include "reference/options.hpp"

namespace pirl::reference {

struct ReferenceSummary {
  ReferenceSolver method = ReferenceSolver::riccati;
  std::string reason;  // why this method was used
  reduction::ProblemKind problem = reduction::ProblemKind::value;
  double T = 0.0;
  // Finite differences: one entry per solved grid axis (per feature for
  // fd_1d_product, both axes of the single grid for fd_2d_adi).
  std::vector<int> fd_points;
  std::vector<std::pair<double, double>> fd_domain;  // truncated domain per feature
  std::vector<double> fd_min_spacing;                // finest grid spacing per feature
  int fd_steps = 0;                                  // time steps (per 1-D solve or of the 2-D solve)
  double fd_dt = 0.0;                                // largest time step used
  // Riccati: max |closed form − adaptive RK45| over P and q at the snapshot
  // times (a cross-check of the closed form); NaN when not computed.
  double ode_check = 0.0;
  double wall_s = 0.0;
};

class ExactSolution {
 public:
  virtual ~ExactSolution() = default;
  // φ(ξ, t) for value problems, F(ξ, t) for safety problems (see above).
  virtual double value(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const = 0;
  // V = −log φ for value problems. Riccati returns it without the round trip
  // through exp, so it stays accurate where φ underflows.
  virtual double cost_to_go(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const;
  virtual std::string method() const { return enum_name(summary_.method); }
  const ReferenceSummary& summary() const { return summary_; }

 protected:
  ReferenceSummary summary_;
  friend std::unique_ptr<ExactSolution> make_exact_solution(const reduction::ReducedModel&, double,
                                                            const std::vector<std::vector<double>>&,
                                                            const std::vector<double>&, const ReferenceOptions&);
};

// Chooses and runs a solver for `model` (k = model.k() features).
//   region[i]: the ξ_i values of interest (the data grid axis); the
//              finite-difference domain and grid concentration follow it,
//              and value() is available on its bounding box (safety: also
//              anywhere outside the safe set, where F = 0).
//   times:     t values at which finite-difference snapshots are kept exactly
//              (on time steps); value() interpolates linearly in t between
//              snapshots. Riccati is exact at every t. May be empty.
// opt.method automatic picks Riccati for value problems with constant α_i,
// drift a_i ξ_i (no intercept) and a quadratic cost, finite differences
// otherwise. Throws InputError naming `reference.method` when the forced
// method does not apply.
std::unique_ptr<ExactSolution> make_exact_solution(const reduction::ReducedModel& model, double T,
                                                   const std::vector<std::vector<double>>& region,
                                                   const std::vector<double>& times,
                                                   const ReferenceOptions& opt);

// Whether Riccati applies to `model`; `why` receives the reason when not.
bool riccati_applies(const reduction::ReducedModel& model, std::string* why = nullptr);

}  // namespace pirl::reference
