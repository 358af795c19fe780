#pragma once
// The kind of a JSON value in words ("a list", "an object", ...), for the readers' error messages.

#include <nlohmann/json.hpp>

namespace trig::data {

inline const char* json_kind(const nlohmann::json& j) {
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

}  // namespace trig::data
