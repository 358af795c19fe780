#include "trig/io/json.h"

#include <limits>

#include "trig/core/error.h"

namespace trig::io {

void check_json_depth(int depth, nlohmann::json::parse_event_t event, const std::string& file) {
  using E = nlohmann::json::parse_event_t;
  if ((event == E::object_start || event == E::array_start) && depth >= kMaxJsonDepth) {
    TRIG_FAIL(file, "", "JSON nested deeper than ", kMaxJsonDepth, " levels");
  }
}

nlohmann::json parse_json(std::string_view text, const std::string& file) {
  try {
    return nlohmann::json::parse(text.begin(), text.end(), [&](int depth, nlohmann::json::parse_event_t event, nlohmann::json&) {
      check_json_depth(depth, event, file);
      return true;
    });
  } catch (const nlohmann::json::exception& e) {
    TRIG_FAIL(file, "", "not valid JSON: ", e.what());
  }
}

const char* json_kind(const nlohmann::json& j) {
  using t = nlohmann::json::value_t;
  switch (j.type()) {
    case t::null: return "null";
    case t::boolean: return "a boolean";
    case t::string: return "a string";
    case t::array: return "a list";
    case t::object: return "an object";
    case t::number_float: return "a float";
    case t::discarded: return "nothing";
    default: return "an integer";
  }
}

int64_t json_integer(const nlohmann::json& v, const std::string& file, const std::string& field) {
  TRIG_CHECK(v.is_number_integer(), file, field, "expected an integer, got ", json_kind(v));
  if (v.is_number_unsigned()) {
    const auto u = v.get<uint64_t>();
    TRIG_CHECK(u <= static_cast<uint64_t>(std::numeric_limits<int64_t>::max()), file, field, "integer ", u,
               " is out of range");
    return static_cast<int64_t>(u);
  }
  return v.get<int64_t>();
}

}  // namespace trig::io
