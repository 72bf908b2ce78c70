// How the value residual is scaled (pde/pde.hpp), without LibTorch's
// headers: the trainer's options name it.
//   plain  r φ − φ_t − G_t φ, as the paper writes it.
//   log    the same divided by φ, i.e. the HJB residual of g = −log φ:
//          r + g_t + Σ αβ_i g_i − ½ Σ α_i (g_i² − g_ii).
//          With the paper's text costs φ is 1e-3..3e-2 at early times, so the
//          plain residual there is ~φ times smaller than near t = T and the
//          loss ignores exactly the region we test on; dividing by φ weights
//          every point by its relative error.
// Safety residuals are always plain (F reaches 0 at the barrier).
#pragma once
#include <array>

#include "core/enum_names.hpp"

namespace pirl::pde {

enum class ResidualScale { plain, log };
constexpr std::array<EnumName<ResidualScale>, 2> enum_names(ResidualScale) {
  return {{{ResidualScale::plain, "plain"}, {ResidualScale::log, "log"}}};
}

}  // namespace pirl::pde
