// Finite differences for the feature-space PDEs, written in the horizon τ
// (value: τ = T − t; safety: τ = t), where both are initial-value problems:
//   value:  φ_τ = ½α φ_ξξ + αβ φ_ξ − r φ,  φ(·, τ=0) = exp(−r_T)
//   safety: F_τ = ½α F_ξξ + αβ F_ξ,        F(·, 0) = 1 on {r > 0}, F = 0 where r ≤ 0
// with α(ξ), αβ(ξ) from the reduced model (any Fit1D) and r from its cost.
//
// Schemes. k = 1: Crank–Nicolson; k = 2: Douglas ADI with θ = ½ (second
// order; features are independent, so there is no mixed derivative). Both
// start with `fd_rannacher_steps` implicit half steps (θ = 1), which damp
// the kink of the safety initial data at the barrier. Space: 3-point
// stencils on a sinh-stretched grid that is finest over the data region;
// drift is differenced centrally where the cell Péclet number
// |αβ| h / (½α) is at most 2, upwind beyond (only far out, where the grid is
// coarse), so the operator stays an M-matrix. Time steps are at most fd_dt
// and land exactly on every requested snapshot time.
//
// Truncated domain. Per feature, the deterministic drift paths from the
// region's ends over [0, T] are widened by far_field_sd standard deviations
// of the linearised process, sd² = α_max (e^{2aT} − 1)/(2a) with a the
// largest drift slope met (α_max T when a ≤ 0); the domain is cut where α
// would vanish. Boundary conditions ("frozen state": the value of a process
// that stops moving at the boundary):
//   value:  Dirichlet φ = exp(−r_T(ξ) − τ r(ξ)) on the far field;
//   safety: Dirichlet F = 0 on a barrier (the domain ends there exactly when
//           a barrier piece is aligned with an axis; other barrier pieces
//           are imposed by F = 0 at grid nodes with r ≤ 0), and F = 1 on a
//           far-field side.
// The influence of the far field on the region decays like
// exp(−far_field_sd²/2), so the choice of far-field value does not show.
#pragma once
#include <memory>
#include <utility>
#include <vector>

#include "reference/exact_solution.hpp"

namespace pirl::reference {

// Finite-difference solution of the reduced problem (value or safety, as
// model.problem says). With opt.fd_split and a separable problem (value:
// quadratic cost; safety: every barrier piece involves one feature) the
// solution is the product of 1-D solutions, for any k; otherwise k <= 2 and
// one k-D grid is solved (InputError naming reference.method for k > 2).
std::unique_ptr<ExactSolution> solve_fd(const reduction::ReducedModel& model, double T,
                                        const std::vector<std::vector<double>>& region,
                                        const std::vector<double>& times, const ReferenceOptions& opt);

// sinh-stretched grid on [lo, hi] with `points` nodes, finest (and nearly
// uniform) over [focus_lo, focus_hi]; both ends are nodes.
std::vector<double> stretched_grid(double lo, double hi, double focus_lo, double focus_hi, int points);

}  // namespace pirl::reference
