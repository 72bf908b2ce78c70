#include "core/error.hpp"

namespace pirl {

void throw_input(const std::string& path, const std::string& message) {
  throw InputError(path.empty() ? message : path + ": " + message);
}

}  // namespace pirl
