// The reduced model: k independent one-dimensional feature processes
//   dξ_i = α_i(ξ_i) β_i(ξ_i) dt + sqrt(α_i(ξ_i)) dB_i
// plus the feature-space cost r(ξ). Every later stage (reduced Monte Carlo,
// reference solvers, PDE residuals) consumes this.
#pragma once
#include <limits>
#include <string>
#include <vector>

#include "systems/cost.hpp"

namespace pirl::reduction {

// A scalar function of one feature: constant, affine, tabulated with
// linear interpolation (and linear extrapolation beyond the table), or a
// Chebyshev interpolant on [grid[0], grid[1]] (spectrally accurate for a
// smooth function; linear extrapolation with the end slopes beyond).
struct Fit1D {
  enum class Kind { constant, affine, table, chebyshev };
  Kind kind = Kind::constant;
  double value = 0.0;                 // constant
  double slope = 0.0, intercept = 0.0;  // affine
  std::vector<double> grid, values;   // table (grid increasing); chebyshev: grid = {lo, hi}, values = coefficients
  double residual = 0.0;  // max |fit - sampled mean| over the fitting grid
  double spread = 0.0;    // max (sup - inf) over level sets, relative (see reduce.hpp)

  static Fit1D constant_fit(double v);
  static Fit1D affine_fit(double slope, double intercept);
  // The interpolant through y_j at the Chebyshev points of the first kind
  // x_j = c + h cos((2j+1)π/(2N)), j = 0..N−1, of [lo, hi] (chebyshev_nodes).
  static Fit1D chebyshev_fit(double lo, double hi, const std::vector<double>& y);
  static std::vector<double> chebyshev_nodes(double lo, double hi, int N);

  double operator()(double xi) const;
  double derivative(double xi) const;
  std::string describe() const;
};

enum class ProblemKind { value, safety };

struct ReducedFeature {
  Fit1D alpha;  // α_i(ξ): diffusion
  Fit1D drift;  // α_i(ξ) β_i(ξ)
  // The feature's natural range (FeatureMap::range): ξ_i never leaves it.
  // A finite end is a boundary of the ξ-process: the reduced sampler
  // reflects steps that overshoot it, and the finite differences end there
  // (degenerate when α vanishes at it, with no boundary data).
  double lower = -std::numeric_limits<double>::infinity();
  double upper = std::numeric_limits<double>::infinity();
};

struct ReducedModel {
  ProblemKind problem = ProblemKind::value;
  std::vector<ReducedFeature> features;
  systems::FeatureCost cost;
  bool exact = false;            // Assumption 1 held within tolerance
  double cross_diffusion = 0.0;  // max |∇p_iᵀσσᵀ∇p_j| / sqrt(a_i a_j), i ≠ j

  int k() const { return int(features.size()); }
  // True when every α_i is constant and every drift affine: the reduced
  // problem is linear-Gaussian and Riccati applies (with a quadratic cost).
  bool is_linear() const;
};

const char* to_string(ProblemKind k);

}  // namespace pirl::reduction
