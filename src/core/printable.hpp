// Text safe to print to a terminal or a log: messages quote their input,
// which may be binary (a config that is a PNG), and raw bytes would make the
// message invalid UTF-8.
#pragma once
#include <string>

namespace pirl {

// Valid UTF-8 sequences, printable ASCII, newlines and tabs are kept; every
// other byte (invalid UTF-8, control characters, DEL) becomes \xNN.
std::string printable(const std::string& text);

}  // namespace pirl
