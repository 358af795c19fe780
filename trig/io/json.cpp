#include "trig/io/json.h"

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

}  // namespace trig::io
