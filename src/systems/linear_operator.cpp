#include "systems/linear_operator.hpp"

#include <stdexcept>
#include <string>
#include <vector>

namespace pirl::systems {

LinearOperator LinearOperator::from_spec(const MatrixSpec& spec) {
  std::vector<Eigen::Triplet<double>> t;
  int n = 0;
  switch (spec.form) {
    case MatrixSpec::Form::dense: {
      n = int(spec.dense.rows());
      for (int i = 0; i < spec.dense.rows(); ++i)
        for (int j = 0; j < spec.dense.cols(); ++j)
          if (spec.dense(i, j) != 0.0) t.emplace_back(i, j, spec.dense(i, j));
      Csr a(spec.dense.rows(), spec.dense.cols());
      a.setFromTriplets(t.begin(), t.end());
      return LinearOperator(std::move(a));
    }
    case MatrixSpec::Form::sparse: {
      Csr a(spec.rows, spec.cols);
      a.setFromTriplets(spec.triplets.begin(), spec.triplets.end());  // duplicates are summed
      return LinearOperator(std::move(a));
    }
    case MatrixSpec::Form::banded_blocks: {
      const int m = spec.block_size;
      n = spec.blocks * m;
      if (spec.diagonal.size() != size_t(spec.blocks))
        throw std::invalid_argument("banded: " + std::to_string(spec.diagonal.size()) + " diagonal entries for " +
                                    std::to_string(spec.blocks) + " blocks");
      t.reserve(size_t(n) * (spec.bands.size() + 1));
      for (int b = 0; b < spec.blocks; ++b) {
        const int o = b * m;
        for (int i = 0; i < m; ++i) {
          const double d = spec.diagonal[size_t(b)];
          if (d != 0.0) t.emplace_back(o + i, o + i, d);
          for (const Band& band : spec.bands) {
            int j = i + band.offset;
            if (spec.circulant) {
              j = ((j % m) + m) % m;
            } else if (j < 0 || j >= m) {
              continue;
            }
            t.emplace_back(o + i, o + j, band.value);
          }
        }
      }
      Csr a(n, n);
      a.setFromTriplets(t.begin(), t.end());
      return LinearOperator(std::move(a));
    }
  }
  return {};
}

}  // namespace pirl::systems
