// Numbers as reports and messages print them.
//
// A number as reports and messages print it: `precision` significant digits
// (std::setprecision), e.g. format_number(0.0123456, 3) = "0.0123".
#pragma once
#include <cstdio>
#include <iomanip>
#include <sstream>
#include <string>

namespace pirl {

inline std::string format_number(double v, int precision = 4) {
  std::ostringstream s;
  s << std::setprecision(precision) << v;
  return s.str();
}

// Scientific notation with four significant digits, as messages print
// losses and step sizes: format_sci(0.000123456) = "1.235e-04".
inline std::string format_sci(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3e", v);
  return b;
}

}  // namespace pirl
