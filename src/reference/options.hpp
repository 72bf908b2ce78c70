// Options of the exact reference solvers (`reference` section of a config).
#pragma once
#include <array>

#include "core/enum_names.hpp"

namespace pirl::reference {

// Which solver gives the truth (ReferenceOptions::method): `automatic`
// ("auto") is Riccati for linear-quadratic value problems, else finite
// differences.
enum class ReferenceMethod { automatic, riccati, fd };
constexpr std::array<EnumName<ReferenceMethod>, 3> enum_names(ReferenceMethod) {
  return {{{ReferenceMethod::automatic, "auto"}, {ReferenceMethod::riccati, "riccati"}, {ReferenceMethod::fd, "fd"}}};
}

// The solver that was used (ReferenceSummary::method).
enum class ReferenceSolver { riccati, fd_1d_product, fd_2d_adi };
constexpr std::array<EnumName<ReferenceSolver>, 3> enum_names(ReferenceSolver) {
  return {{{ReferenceSolver::riccati, "riccati"},
           {ReferenceSolver::fd_1d_product, "fd_1d_product"},
           {ReferenceSolver::fd_2d_adi, "fd_2d_adi"}}};
}

struct ReferenceOptions {
  ReferenceMethod method = ReferenceMethod::automatic;
  int fd_points = 401;          // grid points per feature for finite differences
  double fd_dt = 1e-3;          // largest time step of the finite-difference solver
  double far_field_sd = 8.0;    // truncated domain: this many standard deviations beyond the data
  int fd_rannacher_steps = 4;   // implicit-Euler half steps before Crank–Nicolson / ADI (damp the initial kink)
  bool fd_split = true;         // separable cost / per-feature barriers: solve 1-D per feature and multiply
  double riccati_tol = 1e-12;   // tolerance of the adaptive RK45 solves (matrix Riccati, scalar cross-check)
};

}  // namespace pirl::reference
