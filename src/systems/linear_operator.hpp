// y = A x for a square A stored in CSR form, so a product costs O(nnz).
#pragma once
#include <cstdint>

#include <Eigen/Dense>
#include <Eigen/Sparse>

#include "systems/options.hpp"

namespace pirl::systems {

class LinearOperator {
 public:
  using Csr = Eigen::SparseMatrix<double, Eigen::RowMajor>;

  LinearOperator() = default;
  explicit LinearOperator(Csr a) : a_(std::move(a)) { a_.makeCompressed(); }
  // Builds the matrix from a validated spec (dense, triplets or banded blocks).
  static LinearOperator from_spec(const MatrixSpec& spec);

  int rows() const { return int(a_.rows()); }
  int cols() const { return int(a_.cols()); }
  int64_t nnz() const { return a_.nonZeros(); }
  const Csr& csr() const { return a_; }

  Eigen::VectorXd apply(const Eigen::Ref<const Eigen::VectorXd>& x) const { return a_ * x; }
  Eigen::VectorXd apply_transpose(const Eigen::Ref<const Eigen::VectorXd>& x) const {
    return a_.transpose() * x;
  }
  Eigen::MatrixXd dense() const { return Eigen::MatrixXd(a_); }

 private:
  Csr a_;
};

}  // namespace pirl::systems
