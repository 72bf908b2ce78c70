// Messages that quote their input stay valid UTF-8: a binary "config" (a PNG
// header) is reported with its bytes escaped.
#include <gtest/gtest.h>

#include "support/test_support.hpp"

namespace pirl {
namespace {

bool valid_utf8_text(const std::string& s) {
  for (size_t i = 0; i < s.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 0x80 || (c < 0x20 && c != '\n' && c != '\t')) return false;  // the escaped message is pure ASCII
  }
  return true;
}

TEST(PrintableMessages, BinaryConfigIsReportedWithEscapedBytes) {
  const auto cfg = test::source_path("tests/data/bad_configs/syntax_binary.json");
  for (const char* command : {"reduce", "run"}) {
    const auto r = test::run_pirl({command, cfg});
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("syntax_binary.json:1:1: invalid JSON"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("last read: '\\x89'"), std::string::npos) << r.err;
    EXPECT_TRUE(valid_utf8_text(r.err)) << r.err;
  }
}

}  // namespace
}  // namespace pirl
