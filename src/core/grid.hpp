#pragma once
#include <cmath>
#include <vector>

namespace pirl {

// lo, lo+step, ..., hi (hi included when it lies on the lattice within 1e-9 step).
inline std::vector<double> make_axis(double lo, double hi, double step) {
  std::vector<double> v;
  const long n = long(std::floor((hi - lo) / step + 1e-9));
  for (long i = 0; i <= n; ++i) v.push_back(lo + double(i) * step);
  return v;
}

}  // namespace pirl
