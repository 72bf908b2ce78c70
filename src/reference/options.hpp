// Options of the exact reference solvers (`reference` section of a config).
#pragma once
#include <string>

namespace pirl::reference {

struct ReferenceOptions {
  std::string method = "auto";  // "auto": Riccati for linear-quadratic, else finite differences; "riccati" | "fd"
  int fd_points = 401;          // grid points per feature for finite differences
  double fd_dt = 1e-3;          // time step of the finite-difference solver
  double far_field_sd = 8.0;    // truncated domain: this many standard deviations beyond the data
};

}  // namespace pirl::reference
