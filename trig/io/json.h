#pragma once
// JSON documents read from files (scene.json, DDAD scene and calibration files, trainer_state.json):
// parsed with a nesting limit, so that printing or walking a value from a file cannot recurse without
// bound (docs/reliability.md).
#include <nlohmann/json.hpp>

#include <string>
#include <string_view>

namespace trig::io {

// The deepest nesting accepted: the formats read here nest at most 6 levels.
constexpr int kMaxJsonDepth = 64;

// `text` as JSON; invalid JSON or nesting deeper than kMaxJsonDepth is a trig::Error naming `file`.
nlohmann::json parse_json(std::string_view text, const std::string& file);

// The same check for a parser callback of one's own (nlohmann's `depth` argument): a trig::Error
// naming `file` when a list or object opens at depth kMaxJsonDepth or deeper.
void check_json_depth(int depth, nlohmann::json::parse_event_t event, const std::string& file);

}  // namespace trig::io
