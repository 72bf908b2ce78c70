// A number as reports and messages print it: `precision` significant digits
// (std::setprecision), e.g. format_number(0.0123456, 3) = "0.0123".
#pragma once
#include <iomanip>
#include <sstream>
#include <string>

namespace pirl {

inline std::string format_number(double v, int precision = 4) {
  std::ostringstream s;
  s << std::setprecision(precision) << v;
  return s.str();
}

}  // namespace pirl
