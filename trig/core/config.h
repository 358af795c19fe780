#pragma once
// YAML configs mapped onto typed options structs.
//
// A config file is YAML. `_base_: file.yaml` or `_base_: [a.yaml, b.yaml]` (paths relative to the
// including file) inherits: bases are merged in order, later over earlier, and the file itself over
// its bases (maps merge key by key; lists and scalars replace). `--set a.b.c=value` overrides apply
// last; the value is parsed as YAML, so `--set model.dpt_layers=[4,11,17,23]` works.
//
// Options structs list their fields once, in a `visit` member; reading, writing and unknown-key
// detection all come from that list:
//
//   struct DinoOptions {
//     int64_t depth = 24;
//     std::vector<int64_t> out_layers{4, 11, 17, 23};
//     template <class V> void visit(V&& v) { v("depth", depth); v("out_layers", out_layers); }
//     void check() const { TRIG_CHECK(depth > 0, "", "depth", "must be > 0"); }   // optional
//   };
//   auto dino = trig::read_options<DinoOptions>(config, "model.dino");
//
// Reading is strict: an unknown key, a value of the wrong type or a failed check() is a trig::Error
// that names the file the key came from, the dotted key, and for unknown keys the nearest valid one.
// Keys that are absent keep the struct's defaults.

#include <yaml-cpp/yaml.h>

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "trig/core/error.h"

namespace trig {

class Config {
 public:
  Config();

  // Loads `path` with its `_base_` chain, then applies each "a.b.c=value" override in order.
  static Config load(const std::string& path, const std::vector<std::string>& overrides = {});
  // Parses YAML text; `name` stands in for the file name in errors. `_base_` paths are resolved
  // relative to `base_dir`.
  static Config from_string(const std::string& yaml, const std::string& name = "<string>",
                            const std::string& base_dir = ".");

  // Applies one "a.b.c=value" override (the origin of the key becomes "--set a.b.c").
  void set(const std::string& assignment);

  // The merged document (a map; never holds `_base_`).
  const YAML::Node& root() const { return root_; }
  // The node at a dotted path, or an undefined node when absent.
  YAML::Node at(const std::string& dotted) const;
  bool has(const std::string& dotted) const;
  // The file (or "--set ...") that last set this dotted key; the top file when unknown.
  std::string origin(const std::string& dotted) const;
  const std::string& name() const { return name_; }

  // The resolved config as YAML text; Config::from_string(to_yaml()) gives the same config.
  std::string to_yaml() const;
  // Writes to_yaml() to `path` (trig::Error when it cannot).
  void save(const std::string& path) const;

 private:
  void merge(const YAML::Node& src, const std::string& origin);
  YAML::Node root_;
  std::string name_;
  std::map<std::string, std::string> origins_;
};

// Levenshtein edit distance (used for "did you mean" suggestions).
size_t edit_distance(const std::string& a, const std::string& b);
// The candidate nearest to `key`, or "" when there are none.
std::string nearest_key(const std::string& key, const std::vector<std::string>& candidates);
// Throws trig::Error(file, field, ...) unless value is one of `choices`.
void check_choice(const std::string& value, const std::vector<std::string>& choices, const std::string& field,
                  const std::string& file = "");

namespace config_detail {

// An options struct is anything with a `visit(visitor)` member template.
struct Probe {
  template <class U>
  void operator()(const char*, U&) const {}
};
template <class T, class = void>
struct is_options : std::false_type {};
template <class T>
struct is_options<T, std::void_t<decltype(std::declval<T&>().visit(std::declval<Probe&>()))>> : std::true_type {};

template <class T, class = void>
struct has_check : std::false_type {};
template <class T>
struct has_check<T, std::void_t<decltype(std::declval<const T&>().check())>> : std::true_type {};

template <class T>
struct is_vector : std::false_type {};
template <class T, class A>
struct is_vector<std::vector<T, A>> : std::true_type {};
template <class T>
struct is_optional : std::false_type {};
template <class T>
struct is_optional<std::optional<T>> : std::true_type {};
template <class T>
struct is_string_map : std::false_type {};
template <class V>
struct is_string_map<std::map<std::string, V>> : std::true_type {};

const char* yaml_kind(const YAML::Node& node);
[[noreturn]] void type_error(const std::string& file, const std::string& key, const char* expected,
                             const YAML::Node& node);

// Reads one options struct from a YAML map, recording which keys it knows.
class Reader {
 public:
  Reader(const Config& config, YAML::Node node, std::string prefix)
      : config_(config), node_(std::move(node)), prefix_(std::move(prefix)) {}

  template <class T>
  void operator()(const char* key, T& value) {
    known_.emplace_back(key);
    if (!node_.IsMap()) return;
    const YAML::Node& cnode = node_;
    YAML::Node child = cnode[key];
    if (!child.IsDefined()) return;
    decode(child, join(key), value);
  }

  // Rejects keys of the map that no field claimed.
  void finish() const;

  template <class T>
  void decode(const YAML::Node& node, const std::string& key, T& value) {
    if constexpr (is_options<T>::value) {
      if (!node.IsMap()) type_error(config_.origin(key), key, "a map of options", node);
      read_struct(node, key, value);
    } else if constexpr (is_optional<T>::value) {
      if (node.IsNull()) {
        value.reset();
      } else {
        typename T::value_type inner{};
        if (value) inner = *value;
        decode(node, key, inner);
        value = std::move(inner);
      }
    } else if constexpr (is_vector<T>::value) {
      if (!node.IsSequence()) type_error(config_.origin(key), key, "a list", node);
      T out;
      out.resize(node.size());
      for (size_t i = 0; i < node.size(); ++i) decode(node[i], key + "[" + std::to_string(i) + "]", out[i]);
      value = std::move(out);
    } else if constexpr (is_string_map<T>::value) {
      if (!node.IsMap()) type_error(config_.origin(key), key, "a map", node);
      T out;
      for (const auto& kv : node) {
        const std::string k = kv.first.as<std::string>();
        decode(kv.second, key + "." + k, out[k]);
      }
      value = std::move(out);
    } else {
      decode_scalar(node, key, value);
    }
  }

  template <class T>
  void read_struct(const YAML::Node& node, const std::string& key, T& value) {
    Reader sub(config_, node, key);
    value.visit(sub);
    sub.finish();
    if constexpr (has_check<T>::value) run_check(key, [&] { value.check(); });
  }

 private:
  std::string join(const char* key) const { return prefix_.empty() ? key : prefix_ + "." + key; }
  void run_check(const std::string& key, const std::function<void()>& fn) const;
  void decode_scalar(const YAML::Node& node, const std::string& key, bool& value);
  void decode_scalar(const YAML::Node& node, const std::string& key, int& value);
  void decode_scalar(const YAML::Node& node, const std::string& key, int64_t& value);
  void decode_scalar(const YAML::Node& node, const std::string& key, double& value);
  void decode_scalar(const YAML::Node& node, const std::string& key, float& value);
  void decode_scalar(const YAML::Node& node, const std::string& key, std::string& value);

  const Config& config_;
  YAML::Node node_;
  std::string prefix_;
  std::vector<std::string> known_;
};

// Writes an options struct into a YAML map.
class Writer {
 public:
  explicit Writer(YAML::Node node) : node_(std::move(node)) {}
  template <class T>
  void operator()(const char* key, T& value) {
    node_[key] = encode(value);
  }
  template <class T>
  static YAML::Node encode(T& value) {
    if constexpr (is_options<T>::value) {
      YAML::Node out(YAML::NodeType::Map);
      Writer w(out);
      value.visit(w);
      return out;
    } else if constexpr (is_optional<T>::value) {
      if (!value) return YAML::Node(YAML::NodeType::Null);
      return encode(*value);
    } else if constexpr (is_vector<T>::value) {
      YAML::Node out(YAML::NodeType::Sequence);
      for (auto& v : value) out.push_back(encode(v));
      if constexpr (!is_options<typename T::value_type>::value) out.SetStyle(YAML::EmitterStyle::Flow);
      return out;
    } else if constexpr (is_string_map<T>::value) {
      YAML::Node out(YAML::NodeType::Map);
      for (auto& [k, v] : value) out[k] = encode(v);
      return out;
    } else if constexpr (std::is_floating_point_v<T>) {
      return YAML::Node(format_double(static_cast<double>(value)));
    } else {
      return YAML::Node(value);
    }
  }

 private:
  static std::string format_double(double v);
  YAML::Node node_;
};

}  // namespace config_detail

// Reads options of type T from the map at `section` (dotted; "" = the whole document). An absent
// section gives the defaults (after check()).
template <class T>
T read_options(const Config& config, const std::string& section = "") {
  T value{};
  const YAML::Node node = section.empty() ? config.root() : config.at(section);
  config_detail::Reader reader(config, YAML::Node(YAML::NodeType::Map), section);
  if (node.IsDefined() && !node.IsNull()) {
    reader.decode(node, section.empty() ? std::string() : section, value);
  } else {
    reader.read_struct(YAML::Node(YAML::NodeType::Map), section, value);
  }
  return value;
}

// The options as a YAML map (the inverse of read_options).
template <class T>
YAML::Node write_options(const T& value) {
  T copy = value;
  return config_detail::Writer::encode(copy);
}

// YAML text of a node, as Config::to_yaml writes it.
std::string yaml_to_string(const YAML::Node& node);

}  // namespace trig
