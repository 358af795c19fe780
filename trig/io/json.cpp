#include "trig/io/json.h"

#include <cmath>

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

Eigen::MatrixXd json_matrix(const nlohmann::json& v, int rows, int cols, const std::string& file, const std::string& field) {
  TRIG_CHECK(v.is_array() && v.size() == static_cast<size_t>(rows), file, field, "expected a ", rows, "x", cols,
             " matrix (list of ", rows, " rows)");
  Eigen::MatrixXd m(rows, cols);
  for (int i = 0; i < rows; ++i) {
    TRIG_CHECK(v[i].is_array() && v[i].size() == static_cast<size_t>(cols), file, field, "row ", i, " must have ", cols,
               " numbers");
    for (int j = 0; j < cols; ++j) {
      TRIG_CHECK(v[i][j].is_number(), file, field, "entry (", i, ",", j, ") is ", json_kind(v[i][j]), ", not a number");
      m(i, j) = v[i][j].get<double>();
      TRIG_CHECK(std::isfinite(m(i, j)), file, field, "entry (", i, ",", j, ") is not finite");
    }
  }
  return m;
}

nlohmann::json json_from_matrix(const Eigen::MatrixXd& m) {
  nlohmann::json rows = nlohmann::json::array();
  for (int i = 0; i < m.rows(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (int j = 0; j < m.cols(); ++j) row.push_back(m(i, j));
    rows.push_back(row);
  }
  return rows;
}

}  // namespace trig::io
