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
  // module: σ(x) from the problem module's sigma(x) (systems/user_module.hpp),
  // [N, n, m] or a diagonal [N, n].
  enum class Kind { scalar, diagonal, dense, module };
  Kind kind = Kind::scalar;
  std::string module;         // module: the problem module's file
  int cols = 0;               // module: m (n for a diagonal σ(x))
  bool diagonal_form = false; // module: sigma(x) returns the diagonal [N, n]
  double scalar = 1.0;        // σ = scalar · I
  Eigen::VectorXd diagonal;   // σ = diag(diagonal)
  Eigen::MatrixXd dense;      // σ ∈ R^{n×m}
};

struct DriftSpec {
  enum class Kind { linear, cubic, module };
  Kind kind = Kind::linear;
  std::string module;    // module: f(x) = drift(x) of this problem module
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
  // module: p(x) = features(x) of the problem module `path`.
  enum class Kind { linear, sum, squared_norm, torchscript, module };
  Kind kind = Kind::linear;
  // module: the features' natural range (e.g. [0, inf) for a squared norm),
  // one entry per feature; a finite end where α vanishes is a degenerate
  // boundary that paths never cross.
  std::vector<std::pair<double, double>> bounds;
  Eigen::MatrixXd W;                        // linear: p(x) = W x, W ∈ R^{k×n}
  std::vector<std::pair<int, int>> ranges;  // sum / squared_norm: inclusive index ranges, one per feature
  std::string path;                         // torchscript: encoder file (R^n -> R^k); module: the problem module
  int k = 0;                                // torchscript, module: output dimension
};

// r(ξ): the running cost (value problems) or the barrier (safety problems).
struct CostSpec {
  // module: r(ξ) = running_cost(xi) (value) or barrier(xi) (safety) of the
  // problem module `module`.
  enum class Kind { quadratic, min_affine, decoder, module };
  Kind kind = Kind::quadratic;
  std::string module;                // the problem module (module kind, or a module terminal cost)
  // Value problems: r_T = terminal_cost(xi) of `module` (any running kind).
  bool terminal_module = false;
  std::string running_method = "running_cost";  // module kind: running_cost (value) or barrier (safety)
  int k = 0;                                    // module kind: number of features
  Eigen::VectorXd weights;           // quadratic: r(ξ) = Σ_i w_i ξ_i²
  Eigen::VectorXd terminal_weights;  // quadratic: r_T(ξ) = Σ_i w_T,i ξ_i² (defaults to weights)
  Eigen::MatrixXd C;                 // min_affine: r(ξ) = min_j (C_j · ξ + d_j)
  Eigen::VectorXd d;
  std::string path;                  // decoder: TorchScript file with decode(xi) (pirl features' encoder.pt)
};

}  // namespace pirl::systems
