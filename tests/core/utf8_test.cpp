#include "trig/core/utf8.h"

#include <gtest/gtest.h>

#include <random>
#include <string>

namespace trig {
namespace {

// The well-formed byte sequences of the Unicode Standard, Table 3-7, with the surrogates (ED A0..BF)
// let through as utf8::decode does. Written as ranges per position, independently of the decoder.
// Returns the code point, or -1 when `s` as a whole is not one well-formed sequence.
int64_t reference_decode(const std::string& s) {
  const auto b = [&](size_t i) { return static_cast<unsigned>(static_cast<unsigned char>(s[i])); };
  const auto in = [](unsigned v, unsigned lo, unsigned hi) { return v >= lo && v <= hi; };
  const size_t n = s.size();
  if (n == 1) return b(0) <= 0x7F ? static_cast<int64_t>(b(0)) : -1;
  if (n == 2) {
    if (!in(b(0), 0xC2, 0xDF) || !in(b(1), 0x80, 0xBF)) return -1;
    return (b(0) - 0xC0) * 64 + (b(1) - 0x80);
  }
  if (n == 3) {
    const unsigned lo = b(0) == 0xE0 ? 0xA0 : 0x80;
    if (!in(b(0), 0xE0, 0xEF) || !in(b(1), lo, 0xBF) || !in(b(2), 0x80, 0xBF)) return -1;
    return (b(0) - 0xE0) * 4096 + (b(1) - 0x80) * 64 + (b(2) - 0x80);
  }
  if (n == 4) {
    const unsigned lo = b(0) == 0xF0 ? 0x90 : 0x80, hi = b(0) == 0xF4 ? 0x8F : 0xBF;
    if (!in(b(0), 0xF0, 0xF4) || !in(b(1), lo, hi) || !in(b(2), 0x80, 0xBF) || !in(b(3), 0x80, 0xBF)) return -1;
    return (b(0) - 0xF0) * 262144 + (b(1) - 0x80) * 4096 + (b(2) - 0x80) * 64 + (b(3) - 0x80);
  }
  return -1;
}

// decode() on the whole string: the code point when it takes exactly all of `s`, else -1.
int64_t decode_whole(const std::string& s) {
  const utf8::Step step = utf8::decode(s, 0);
  if (step.error) {
    EXPECT_EQ(step.length, 0u);
    EXPECT_LT(step.error_at, s.size());
    return -1;
  }
  return step.length == s.size() ? static_cast<int64_t>(step.code_point) : -1;
}

TEST(Utf8, AgreesWithTheStandardsTableOnEverySequenceUpToThreeBytes) {
  std::string s;
  for (unsigned a = 0; a < 256; ++a) {
    s.assign(1, static_cast<char>(a));
    ASSERT_EQ(decode_whole(s), reference_decode(s)) << a;
    for (unsigned b = 0; b < 256; ++b) {
      s.assign({static_cast<char>(a), static_cast<char>(b)});
      ASSERT_EQ(decode_whole(s), reference_decode(s)) << a << " " << b;
      if (a < 0xE0 || a > 0xEF) continue;  // other 3-byte strings fail on the first two bytes already
      for (unsigned c = 0; c < 256; ++c) {
        s.assign({static_cast<char>(a), static_cast<char>(b), static_cast<char>(c)});
        ASSERT_EQ(decode_whole(s), reference_decode(s)) << a << " " << b << " " << c;
      }
    }
  }
}

TEST(Utf8, AgreesWithTheStandardsTableOnFourByteSequences) {
  // Every lead and second byte, random third and fourth bytes (biased to continuation bytes).
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> any(0, 255), cont(0x80, 0xBF);
  std::string s(4, '\0');
  int valid = 0;
  for (unsigned a = 0xF0; a < 256; ++a) {
    for (unsigned b = 0; b < 256; ++b) {
      for (int k = 0; k < 8; ++k) {
        s = {static_cast<char>(a), static_cast<char>(b), static_cast<char>(k < 6 ? cont(rng) : any(rng)),
             static_cast<char>(k < 4 ? cont(rng) : any(rng))};
        const int64_t expected = reference_decode(s);
        ASSERT_EQ(decode_whole(s), expected) << a << " " << b;
        valid += expected >= 0;
      }
    }
  }
  EXPECT_GT(valid, 1000);
  // The largest code point and one past it.
  EXPECT_EQ(decode_whole("\xF4\x8F\xBF\xBF"), 0x10FFFF);
  EXPECT_STREQ(utf8::decode("\xF4\x90\x80\x80", 0).error, "a code point above U+10FFFF");
}

TEST(Utf8, ErrorsSayWhatAndWhere) {
  const std::string text = "ab\xC3(";
  const utf8::Step bad = utf8::decode(text, 2);
  EXPECT_STREQ(bad.error, "a bad continuation byte");
  EXPECT_EQ(bad.error_at, 3u);
  EXPECT_STREQ(utf8::decode("\xE2\x82", 0).error, "a truncated sequence");
  EXPECT_STREQ(utf8::decode("\x80", 0).error, "a byte that cannot start a sequence");
  EXPECT_STREQ(utf8::decode("\xC0\xAF", 0).error, "an overlong form");
  const utf8::Step surrogate = utf8::decode("\xED\xA0\x80", 0);
  EXPECT_EQ(surrogate.error, nullptr);
  EXPECT_TRUE(utf8::is_surrogate(surrogate.code_point));
}

}  // namespace
}  // namespace trig
