#include <gtest/gtest.h>

#include "core/printable.hpp"

namespace pirl {
namespace {

TEST(Printable, KeepsTextAndValidUtf8AndEscapesEveryOtherByte) {
  EXPECT_EQ(printable("system.A: expected 3x3, got 3x2\nresume with: pirl run"),
            "system.A: expected 3x3, got 3x2\nresume with: pirl run");
  EXPECT_EQ(printable("\xce\xbe = p(x), \xe2\x88\x87V, \xf0\x9f\x98\x80"), "\xce\xbe = p(x), \xe2\x88\x87V, \xf0\x9f\x98\x80");
  EXPECT_EQ(printable("last read: '\x89'"), "last read: '\\x89'");
  EXPECT_EQ(printable(std::string("a\0b\r\x1b[31m\x7f", 10)), "a\\x00b\\x0d\\x1b[31m\\x7f");
  // Invalid sequences: a lone continuation byte, a truncated sequence, an
  // overlong encoding, a UTF-16 surrogate and a code point above U+10FFFF.
  EXPECT_EQ(printable("\x80"), "\\x80");
  EXPECT_EQ(printable("\xe2\x88"), "\\xe2\\x88");
  EXPECT_EQ(printable("\xc0\xaf"), "\\xc0\\xaf");
  EXPECT_EQ(printable("\xed\xa0\x80"), "\\xed\\xa0\\x80");
  EXPECT_EQ(printable("\xf4\x90\x80\x80"), "\\xf4\\x90\\x80\\x80");
}

}  // namespace
}  // namespace pirl
