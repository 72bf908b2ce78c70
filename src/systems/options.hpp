// Plain-data descriptions of a stochastic system, its features and its cost,
// as read from a config (io/ validates them). The classes in sde.hpp,
// features.hpp and cost.hpp are built from these.
#pragma once
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Dense>
#include <Eigen/Sparse>

namespace pirl::systems {

// a_{i,(i+offset) mod m} = value inside every block (circulant) or without
// wrap-around (banded).
struct Band {
  int offset = 0;
  double value = 0.0;
};

struct MatrixSpec {
  enum class Form { dense, sparse, banded_blocks };
  Form form = Form::dense;
  Eigen::MatrixXd dense;                         // dense: the matrix
  int rows = 0, cols = 0;                        // sparse: shape
  std::vector<Eigen::Triplet<double>> triplets;  // sparse: (i, j, value)
  int blocks = 1;                                // banded: number of blocks (same bands, own diagonal)
  int block_size = 0;                            // banded: size of each block
  std::vector<double> diagonal;                  // banded: a_ii, one entry per block
  std::vector<Band> bands;                       // banded: off-diagonals
  bool circulant = true;                         // banded: wrap offsets mod block_size
};

struct DiffusionSpec {
  enum class Kind { scalar, diagonal, dense };
  Kind kind = Kind::scalar;
  double scalar = 1.0;        // σ = scalar · I
  Eigen::VectorXd diagonal;   // σ = diag(diagonal)
  Eigen::MatrixXd dense;      // σ ∈ R^{n×m}
};

struct DriftSpec {
  enum class Kind { linear, cubic };
  Kind kind = Kind::linear;
  MatrixSpec A;          // linear: f(x) = A x
  double theta = 1.0;    // cubic: f(x)_i = -theta * x_i^3
};

// Nominal feedback for safety problems: u = K x (zero when K is empty).
struct NominalSpec {
  Eigen::MatrixXd K;
};

struct SystemOptions {
  int dim = 0;            // n
  DriftSpec drift;
  DiffusionSpec sigma;
  NominalSpec nominal;
};

struct FeatureSpec {
  enum class Kind { linear, sum, squared_norm, torchscript };
  Kind kind = Kind::linear;
  Eigen::MatrixXd W;                        // linear: p(x) = W x, W ∈ R^{k×n}
  std::vector<std::pair<int, int>> ranges;  // sum / squared_norm: inclusive index ranges, one per feature
  std::string path;                         // torchscript: encoder file (R^n -> R^k)
  int k = 0;                                // torchscript: output dimension
};

// r(ξ): the running cost (value problems) or the barrier (safety problems).
struct CostSpec {
  enum class Kind { quadratic, min_affine, decoder };
  Kind kind = Kind::quadratic;
  Eigen::VectorXd weights;           // quadratic: r(ξ) = Σ_i w_i ξ_i²
  Eigen::VectorXd terminal_weights;  // quadratic: r_T(ξ) = Σ_i w_T,i ξ_i² (defaults to weights)
  Eigen::MatrixXd C;                 // min_affine: r(ξ) = min_j (C_j · ξ + d_j)
  Eigen::VectorXd d;
  std::string path;                  // decoder: TorchScript file with decode(xi) (pirl features' encoder.pt)
};

}  // namespace pirl::systems
