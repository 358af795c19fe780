#pragma once
// Small text helpers shared by the dataset readers (reader options, calibration files).

#include <cctype>
#include <cstdint>
#include <exception>
#include <sstream>
#include <string>
#include <vector>

namespace trig::data {

inline std::string upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

inline std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

// "a, b,,c" -> {"a", "b", "c"}: comma-separated, trimmed, empty items dropped.
inline std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    item = trim(item);
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

// The whole of `s` as an integer >= 1 (no trailing characters); false when it is not one.
inline bool parse_positive_int(const std::string& s, int64_t& out) {
  size_t used = 0;
  int64_t v = 0;
  try {
    v = std::stoll(s, &used);
  } catch (const std::exception&) {
    return false;
  }
  if (used != s.size() || used == 0 || v < 1) return false;
  out = v;
  return true;
}

}  // namespace trig::data
