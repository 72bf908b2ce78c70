// Options of the exact reference solvers (`reference` section of a config).
#pragma once
#include <string>

namespace pirl::reference {

struct ReferenceOptions {
  std::string method = "auto";  // "auto": Riccati for linear-quadratic value problems, else finite differences; "riccati" | "fd"
  int fd_points = 401;          // grid points per feature for finite differences
  double fd_dt = 1e-3;          // largest time step of the finite-difference solver
  double far_field_sd = 8.0;    // truncated domain: this many standard deviations beyond the data
  int fd_rannacher_steps = 4;   // implicit-Euler half steps before Crank–Nicolson / ADI (damp the initial kink)
  bool fd_split = true;         // separable cost / per-feature barriers: solve 1-D per feature and multiply
  double riccati_tol = 1e-12;   // tolerance of the adaptive RK45 solves (matrix Riccati, scalar cross-check)
};

}  // namespace pirl::reference
