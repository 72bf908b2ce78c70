// Start points of a Monte Carlo run: feature-space grids and their lift to
// states x with p(x) = ξ.
#pragma once
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "sampling/options.hpp"
#include "systems/features.hpp"

namespace pirl::sampling {

// The tensor grid of the axes, first axis slowest (row-major).
std::vector<Eigen::VectorXd> tensor_grid(const std::vector<std::vector<double>>& axes);

// Checks that every ξ lies in the range of the features; the message names
// `where` ("grid.xi") and the offending axis and value (InputError).
void check_feature_range(const systems::FeatureMap& features, const std::vector<Eigen::VectorXd>& xi,
                         const std::string& where);

// Lift::min_norm: FeatureMap::lift (the minimum-norm state for linear p;
// x_i = ξ/500 for a sum over 500 coordinates). Lift::state: the given x₀
// moved onto the level set: x₀ + Wᵀ(WWᵀ)⁻¹(ξ − Wx₀) for linear p, otherwise
// Gauss–Newton steps with a finite-difference Jacobian. Throws
// RuntimeFailure when a lifted state misses its level set.
std::vector<Eigen::VectorXd> lift_starts(const systems::FeatureMap& features,
                                         const std::vector<Eigen::VectorXd>& xi, Lift lift,
                                         const Eigen::VectorXd& lift_state);

}  // namespace pirl::sampling
