// The reduced model: k independent one-dimensional feature processes
//   dξ_i = α_i(ξ_i) β_i(ξ_i) dt + sqrt(α_i(ξ_i)) dB_i
// plus the feature-space cost r(ξ). Every later stage (reduced Monte Carlo,
// reference solvers, PDE residuals) consumes this.
#pragma once
#include <string>
#include <vector>

#include "systems/cost.hpp"

namespace pirl::reduction {

// A scalar function of one feature: constant, affine, or tabulated with
// linear interpolation (and linear extrapolation beyond the table).
struct Fit1D {
  enum class Kind { constant, affine, table };
  Kind kind = Kind::constant;
  double value = 0.0;                 // constant
  double slope = 0.0, intercept = 0.0;  // affine
  std::vector<double> grid, values;   // table (grid increasing)
  double residual = 0.0;  // max |fit - sampled mean| over the fitting grid
  double spread = 0.0;    // max (sup - inf) over level sets, relative (see reduce.hpp)

  static Fit1D constant_fit(double v);
  static Fit1D affine_fit(double slope, double intercept);

  double operator()(double xi) const;
  double derivative(double xi) const;
  std::string describe() const;
};

enum class ProblemKind { value, safety };

struct ReducedFeature {
  Fit1D alpha;  // α_i(ξ): diffusion
  Fit1D drift;  // α_i(ξ) β_i(ξ)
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
