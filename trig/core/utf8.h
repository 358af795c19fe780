#pragma once
// UTF-8 decoding for the parsers that check text (pickled strings, config keys). One step decodes one
// code point; the caller decides what to do with surrogates and other code points it refuses.

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace trig::utf8 {

struct Step {
  uint32_t code_point = 0;
  size_t length = 0;            // bytes taken (1–4); 0 when `error` is set
  const char* error = nullptr;  // what is wrong, e.g. "a truncated sequence"
  size_t error_at = 0;          // offset in the text of the byte at fault
};

// Decodes the code point that starts at s[i] (i < s.size()). Refused: bytes that cannot start a
// sequence (continuation bytes, 0xF8–0xFF), truncated sequences, bad continuation bytes, overlong forms
// and code points above U+10FFFF. Surrogates (U+D800–U+DFFF) are returned as they are: Python's
// 'surrogatepass' writes them into pickles.
inline Step decode(std::string_view s, size_t i) {
  const auto byte = [&](size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned lead = byte(i);
  if (lead < 0x80) return {lead, 1, nullptr, 0};
  const size_t length = (lead & 0xE0) == 0xC0 ? 2 : (lead & 0xF0) == 0xE0 ? 3 : (lead & 0xF8) == 0xF0 ? 4 : 0;
  if (length == 0) return {0, 0, "a byte that cannot start a sequence", i};
  if (i + length > s.size()) return {0, 0, "a truncated sequence", i};
  uint32_t cp = lead & (0x7Fu >> length);
  for (size_t j = 1; j < length; ++j) {
    if ((byte(i + j) & 0xC0) != 0x80) return {0, 0, "a bad continuation byte", i + j};
    cp = cp << 6 | (byte(i + j) & 0x3Fu);
  }
  constexpr uint32_t kMinCodePoint[] = {0, 0, 0x80, 0x800, 0x10000};
  if (cp < kMinCodePoint[length]) return {0, 0, "an overlong form", i};
  if (cp > 0x10FFFF) return {0, 0, "a code point above U+10FFFF", i};
  return {cp, length, nullptr, 0};
}

inline bool is_surrogate(uint32_t cp) { return cp >= 0xD800 && cp <= 0xDFFF; }

}  // namespace trig::utf8
