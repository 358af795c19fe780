#pragma once
// JSON documents read from files (scene.json, DDAD scene and calibration files, trainer_state.json):
// parsed with a nesting limit, so that printing or walking a value from a file cannot recurse without
// bound (docs/reliability.md).
#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <cstdint>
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

// The kind of a JSON value in words ("a list", "an object", ...), for error messages.
const char* json_kind(const nlohmann::json& j);

// `v` as an integer: a JSON integer within int64. A float (even 8.0 or 1e20, which get<int64_t>()
// would truncate or take out of range), an unsigned above 2^63 - 1 or any other kind is a trig::Error
// naming `file` and `field`.
int64_t json_integer(const nlohmann::json& v, const std::string& file, const std::string& field);

// `v` as a rows×cols matrix: a list of `rows` lists of `cols` finite numbers, else a trig::Error naming
// `file` and `field` (and the row or entry). json_from_matrix writes that form (row-major nested lists).
Eigen::MatrixXd json_matrix(const nlohmann::json& v, int rows, int cols, const std::string& file, const std::string& field);
nlohmann::json json_from_matrix(const Eigen::MatrixXd& m);

}  // namespace trig::io
