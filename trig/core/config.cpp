#include "trig/core/config.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>

#include "trig/core/utf8.h"

namespace fs = std::filesystem;

namespace trig {
namespace {

constexpr const char* kBaseKey = "_base_";
constexpr int kMaxBaseDepth = 32;
// Files read for one config, bases included: a base shared by several parents is read once per parent,
// so fan-out alone could make the reads exponential in the depth.
constexpr int kMaxConfigFiles = 256;

// A config's keys are names: valid UTF-8 of at most kMaxKeyBytes bytes, no control characters. YAML
// limits an implicit key to 1024 characters (YAML 1.2 §7.4) and yaml-cpp's emitter writes every key
// implicitly, so a longer key made to_yaml() — the text saved in every checkpoint — unreadable (found
// by fuzz_config_yaml). The emitter escapes C1 controls as up to 6 bytes (so 256 bytes emit as at most
// 770) and writes U+FFFD, 3 bytes, for each byte of invalid UTF-8, so an invalid key would read back
// longer than it was.
constexpr size_t kMaxKeyBytes = 256;

// Why `key` is not a key name, or "" when it is one. Beyond invalid UTF-8, the noncharacters yaml-cpp's
// emitter replaces (U+FDD0–U+FDEF, U+xxFFFE/F) are refused too.
std::string key_name_problem(const std::string& key) {
  if (key.size() > kMaxKeyBytes) {
    return detail::cat("a key of ", key.size(), " bytes ('", key.substr(0, 40), "...'); keys are names of at most ",
                       kMaxKeyBytes, " bytes");
  }
  const auto at = [&](size_t i, const std::string& what) {
    char hex[8];
    std::snprintf(hex, sizeof hex, "0x%02x", static_cast<unsigned char>(key[i]));
    return detail::cat("the key '", key, "' ", what, " (byte ", hex, " at offset ", i, "); keys are names");
  };
  for (size_t i = 0; i < key.size();) {
    const utf8::Step step = utf8::decode(key, i);
    if (step.error) return at(step.error_at, std::string("is not valid UTF-8: ") + step.error);
    const uint32_t cp = step.code_point;
    if (cp < 0x20 || cp == 0x7F) return at(i, "contains a control character");
    if (utf8::is_surrogate(cp)) return at(i, "is not valid UTF-8: a surrogate");
    if ((cp >= 0xFDD0 && cp <= 0xFDEF) || (cp & 0xFFFE) == 0xFFFE) {
      return at(i, "holds a noncharacter, which yaml-cpp writes as U+FFFD");
    }
    i += step.length;
  }
  return {};
}

void check_key_name(const std::string& key, const std::string& file, const std::string& where) {
  const std::string problem = key_name_problem(key);
  TRIG_CHECK(problem.empty(), file, where, problem);
}

// Anchors and aliases make a document a graph whose paths can outnumber its nodes exponentially (and
// yaml-cpp lets an alias close a cycle); merging walks paths. A document is refused when its nodes,
// counted along paths, exceed kMaxYamlPaths or nest deeper than kMaxYamlDepth (docs/reliability.md).
// The configs in configs/ have a few hundred nodes and depth < 8.
constexpr int64_t kMaxYamlPaths = int64_t{1} << 20;
constexpr int kMaxYamlDepth = 64;

void check_yaml_size(const YAML::Node& root, const std::string& name) {
  int64_t visited = 0;
  // The keys and list indices down to the node being walked, joined only for an error message.
  std::vector<std::string> trail;
  const auto path = [&] {
    std::string p;
    for (const auto& t : trail) p += (p.empty() || t[0] == '[' ? "" : ".") + t;
    return p;
  };
  std::function<void(const YAML::Node&, int)> walk = [&](const YAML::Node& n, int depth) {
    TRIG_CHECK(++visited <= kMaxYamlPaths, name, "", "more than ", kMaxYamlPaths,
               " nodes counted along paths (anchors and aliases expand)");
    TRIG_CHECK(depth <= kMaxYamlDepth, name, "", "nested deeper than ", kMaxYamlDepth, " levels");
    if (n.IsMap()) {
      for (const auto& kv : n) {
        // Keys of maps inside lists are checked here too: Config::merge copies lists whole.
        if (kv.first.IsScalar()) {
          const std::string problem = key_name_problem(kv.first.Scalar());
          TRIG_CHECK(problem.empty(), name, path(), problem);
        }
        walk(kv.first, depth + 1);
        trail.push_back(kv.first.IsScalar() ? kv.first.Scalar() : "?");
        walk(kv.second, depth + 1);
        trail.pop_back();
      }
    } else if (n.IsSequence()) {
      int64_t i = 0;
      for (const auto& c : n) {
        trail.push_back("[" + std::to_string(i++) + "]");
        walk(c, depth + 1);
        trail.pop_back();
      }
    }
  };
  walk(root, 0);
}

YAML::Node parse_yaml(const std::string& text, const std::string& name) {
  YAML::Node node;
  try {
    node = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    TRIG_FAIL(name, "", "YAML syntax error at line ", e.mark.line + 1, ", column ", e.mark.column + 1, ": ", e.msg);
  }
  check_yaml_size(node, name);
  if (!node.IsDefined() || node.IsNull()) return YAML::Node(YAML::NodeType::Map);
  TRIG_CHECK(node.IsMap(), name, "", "a config must be a YAML map of keys, got ", config_detail::yaml_kind(node));
  return node;
}

std::string read_text(const fs::path& path) {
  std::error_code ec;
  TRIG_CHECK(fs::exists(path, ec), path.string(), "", "config file not found");
  TRIG_CHECK(!fs::is_directory(path, ec), path.string(), "", "is a directory, expected a YAML file");
  constexpr std::uintmax_t kMaxConfigBytes = 16u << 20;  // configs are a few kB
  const auto bytes = fs::file_size(path, ec);
  TRIG_CHECK(ec || bytes <= kMaxConfigBytes, path.string(), "", "is ", bytes, " bytes; a config may have at most 16 MiB");
  std::ifstream in(path, std::ios::binary);
  TRIG_CHECK(in.good(), path.string(), "", "cannot open config file");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return text;
}

// A mapping key as text. YAML allows any node as a key ("? [a, b]: 1"); a config's keys are names, and
// yaml-cpp's as<std::string>() would throw its own exception for the rest (found by fuzz_rig_yaml).
std::string key_text(const YAML::Node& key, const std::string& file, const std::string& where) {
  TRIG_CHECK(key.IsScalar(), file, where, "keys must be plain names, got a ", config_detail::yaml_kind(key), " as a key");
  return key.Scalar();
}

std::vector<std::string> base_list(const YAML::Node& node, const std::string& name) {
  const YAML::Node base = node[kBaseKey];
  std::vector<std::string> out;
  if (!base.IsDefined() || base.IsNull()) return out;
  if (base.IsScalar()) {
    out.push_back(base.as<std::string>());
  } else if (base.IsSequence()) {
    for (const auto& b : base) {
      TRIG_CHECK(b.IsScalar(), name, kBaseKey, "entries must be file names, got ", config_detail::yaml_kind(b));
      out.push_back(b.as<std::string>());
    }
  } else {
    TRIG_FAIL(name, kBaseKey, "must be a file name or a list of file names, got ", config_detail::yaml_kind(base));
  }
  return out;
}

std::vector<std::string> split_dotted(const std::string& dotted) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (start <= dotted.size()) {
    const size_t dot = dotted.find('.', start);
    const size_t end = dot == std::string::npos ? dotted.size() : dot;
    parts.push_back(dotted.substr(start, end - start));
    if (dot == std::string::npos) break;
    start = dot + 1;
  }
  return parts;
}

}  // namespace

namespace config_detail {

const char* yaml_kind(const YAML::Node& node) {
  switch (node.Type()) {
    case YAML::NodeType::Null: return "null";
    case YAML::NodeType::Scalar: return "a scalar";
    case YAML::NodeType::Sequence: return "a list";
    case YAML::NodeType::Map: return "a map";
    default: return "nothing";
  }
}

void type_error(const std::string& file, const std::string& key, const char* expected, const YAML::Node& node) {
  if (node.IsScalar()) TRIG_FAIL(file, key, "expected ", expected, ", got '", node.Scalar(), "'");
  TRIG_FAIL(file, key, "expected ", expected, ", got ", yaml_kind(node));
}

void Reader::finish() const {
  if (!node_.IsMap()) return;
  for (const auto& kv : node_) {
    const std::string key = key_text(kv.first, config_.origin(prefix_), prefix_);
    if (std::find(known_.begin(), known_.end(), key) != known_.end()) continue;
    const std::string full = join(key.c_str());
    std::string valid;
    for (const auto& k : known_) valid += (valid.empty() ? "" : ", ") + k;
    const std::string near = nearest_key(key, known_);
    TRIG_FAIL(config_.origin(full), full, "unknown key",
              near.empty() ? std::string() : "; did you mean '" + (prefix_.empty() ? near : prefix_ + "." + near) + "'?",
              " (valid keys here: ", valid.empty() ? "none" : valid, ")");
  }
}

void Reader::run_check(const std::string& key, const std::function<void()>& fn) const {
  try {
    fn();
  } catch (const Error& e) {
    const std::string field = e.field().empty() ? key : (key.empty() ? e.field() : key + "." + e.field());
    throw Error(e.file().empty() ? config_.origin(field) : e.file(), field, e.reason());
  }
}

void Reader::decode_scalar(const YAML::Node& node, const std::string& key, bool& value) {
  if (!node.IsScalar()) type_error(config_.origin(key), key, "true or false", node);
  try {
    value = node.as<bool>();
  } catch (const YAML::Exception&) {
    type_error(config_.origin(key), key, "true or false", node);
  }
}

void Reader::decode_scalar(const YAML::Node& node, const std::string& key, int64_t& value) {
  if (!node.IsScalar()) type_error(config_.origin(key), key, "an integer", node);
  try {
    value = node.as<int64_t>();
  } catch (const YAML::Exception&) {
    type_error(config_.origin(key), key, "an integer", node);
  }
}

void Reader::decode_scalar(const YAML::Node& node, const std::string& key, int& value) {
  int64_t wide = 0;
  decode_scalar(node, key, wide);
  TRIG_CHECK(wide >= std::numeric_limits<int>::min() && wide <= std::numeric_limits<int>::max(),
             config_.origin(key), key, "integer ", wide, " is out of range");
  value = static_cast<int>(wide);
}

void Reader::decode_scalar(const YAML::Node& node, const std::string& key, double& value) {
  if (!node.IsScalar()) type_error(config_.origin(key), key, "a number", node);
  try {
    value = node.as<double>();
  } catch (const YAML::Exception&) {
    type_error(config_.origin(key), key, "a number", node);
  }
}

void Reader::decode_scalar(const YAML::Node& node, const std::string& key, float& value) {
  double wide = 0;
  decode_scalar(node, key, wide);
  value = static_cast<float>(wide);
}

void Reader::decode_scalar(const YAML::Node& node, const std::string& key, std::string& value) {
  if (!node.IsScalar()) type_error(config_.origin(key), key, "a string", node);
  value = node.Scalar();
}

std::string Writer::format_double(double v) {
  if (std::isnan(v)) return ".nan";
  if (std::isinf(v)) return v > 0 ? ".inf" : "-.inf";
  // The shortest decimal form that reads back to the same double.
  char buf[64];
  for (int precision = 6; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof(buf), "%.*g", precision, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  std::string s = buf;
  // Keep a float looking like a float, so the written YAML says what it is.
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

}  // namespace config_detail

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t sub = prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1);
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, sub});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

std::string nearest_key(const std::string& key, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_d = std::numeric_limits<size_t>::max();
  for (const auto& c : candidates) {
    const size_t d = edit_distance(key, c);
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  return best;
}

void check_choice(const std::string& value, const std::vector<std::string>& choices, const std::string& field,
                  const std::string& file) {
  if (std::find(choices.begin(), choices.end(), value) != choices.end()) return;
  std::string list;
  for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
  const std::string near = nearest_key(value, choices);
  TRIG_FAIL(file, field, "'", value, "' is not one of ", list, near.empty() ? "" : "; did you mean '" + near + "'?");
}

Config::Config() : root_(YAML::NodeType::Map), name_("<defaults>") {}

namespace {

void load_recursive(const fs::path& file, std::vector<fs::path>& chain, int& files_read,
                    const std::function<void(const YAML::Node&, const std::string&)>& merge) {
  const fs::path canonical = fs::weakly_canonical(file);
  for (const auto& c : chain) {
    if (c == canonical) {
      std::string cycle;
      for (const auto& p : chain) cycle += p.string() + " -> ";
      TRIG_FAIL(file.string(), kBaseKey, "inheritance cycle: ", cycle, canonical.string());
    }
  }
  TRIG_CHECK(chain.size() < kMaxBaseDepth, file.string(), kBaseKey, "inheritance is deeper than ", kMaxBaseDepth);
  TRIG_CHECK(++files_read <= kMaxConfigFiles, file.string(), kBaseKey, "more than ", kMaxConfigFiles,
             " config files read through _base_ for one config");
  const YAML::Node node = parse_yaml(read_text(file), file.string());
  chain.push_back(canonical);
  for (const auto& base : base_list(node, file.string())) {
    fs::path base_path = base;
    if (base_path.is_relative()) base_path = file.parent_path() / base_path;
    std::error_code ec;
    TRIG_CHECK(fs::exists(base_path, ec), file.string(), kBaseKey, "base config '", base, "' not found (looked for ",
               base_path.string(), ")");
    load_recursive(base_path, chain, files_read, merge);
  }
  chain.pop_back();
  merge(node, file.string());
}

}  // namespace

Config Config::load(const std::string& path, const std::vector<std::string>& overrides) {
  Config config;
  config.name_ = path;
  std::vector<fs::path> chain;
  int files_read = 0;
  load_recursive(path, chain, files_read, [&](const YAML::Node& n, const std::string& origin) { config.merge(n, origin); });
  for (const auto& o : overrides) config.set(o);
  return config;
}

Config Config::from_string(const std::string& yaml, const std::string& name, const std::string& base_dir) {
  Config config;
  config.name_ = name;
  const YAML::Node node = parse_yaml(yaml, name);
  std::vector<fs::path> chain;
  int files_read = 0;
  for (const auto& base : base_list(node, name)) {
    fs::path base_path = base;
    if (base_path.is_relative()) base_path = fs::path(base_dir) / base_path;
    load_recursive(base_path, chain, files_read, [&](const YAML::Node& n, const std::string& origin) { config.merge(n, origin); });
  }
  config.merge(node, name);
  return config;
}

void Config::merge(const YAML::Node& src, const std::string& origin) {
  std::function<void(YAML::Node, const YAML::Node&, const std::string&)> rec =
      [&](YAML::Node dst, const YAML::Node& from, const std::string& prefix) {
        for (const auto& kv : from) {
          const std::string key = key_text(kv.first, origin, prefix);
          if (prefix.empty() && key == kBaseKey) continue;
          const std::string dotted = prefix.empty() ? key : prefix + "." + key;
          origins_[dotted] = origin;
          YAML::Node existing = dst[key];
          if (kv.second.IsMap() && existing.IsDefined() && existing.IsMap()) {
            rec(existing, kv.second, dotted);
          } else {
            dst[key] = YAML::Clone(kv.second);
            if (kv.second.IsMap()) {
              // Record every leaf under a freshly copied map.
              std::function<void(const YAML::Node&, const std::string&)> mark = [&](const YAML::Node& n,
                                                                                     const std::string& p) {
                for (const auto& c : n) {
                  const std::string d = p + "." + key_text(c.first, origin, p);
                  origins_[d] = origin;
                  if (c.second.IsMap()) mark(c.second, d);
                }
              };
              mark(kv.second, dotted);
            }
          }
        }
      };
  rec(root_, src, "");
}

void Config::set(const std::string& assignment) {
  const size_t eq = assignment.find('=');
  TRIG_CHECK(eq != std::string::npos && eq > 0, "--set", assignment, "expected key=value (e.g. train.lr=1e-4)");
  const std::string key = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);
  const auto parts = split_dotted(key);
  for (const auto& p : parts) {
    TRIG_CHECK(!p.empty(), "--set", key, "empty component in the dotted key");
    check_key_name(p, "--set", key);
  }
  YAML::Node value;
  try {
    value = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    TRIG_FAIL("--set", key, "cannot parse value '", text, "': ", e.msg);
  }
  if (!value.IsDefined()) value = YAML::Node(YAML::NodeType::Null);
  YAML::Node cur;
  cur.reset(root_);
  std::string walked;
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    walked += (walked.empty() ? "" : ".") + parts[i];
    YAML::Node next = cur[parts[i]];
    if (!next.IsDefined() || next.IsNull()) {
      cur[parts[i]] = YAML::Node(YAML::NodeType::Map);
      next.reset(cur[parts[i]]);
    }
    TRIG_CHECK(next.IsMap(), "--set", key, "'", walked, "' is ", config_detail::yaml_kind(next), ", not a map");
    cur.reset(next);
  }
  cur[parts.back()] = value;
  const std::string origin = "--set " + key;
  origins_[key] = origin;
  if (value.IsMap()) {
    for (const auto& c : value) origins_[key + "." + key_text(c.first, origin, key)] = origin;
  }
}

YAML::Node Config::at(const std::string& dotted) const {
  if (dotted.empty()) return root_;
  YAML::Node cur;
  cur.reset(root_);
  for (const auto& part : split_dotted(dotted)) {
    if (!cur.IsMap()) return YAML::Node(YAML::NodeType::Undefined);
    const YAML::Node& ccur = cur;
    YAML::Node next = ccur[part];
    if (!next.IsDefined()) return YAML::Node(YAML::NodeType::Undefined);
    cur.reset(next);
  }
  return cur;
}

bool Config::has(const std::string& dotted) const { return at(dotted).IsDefined(); }

std::string Config::origin(const std::string& dotted) const {
  std::string key = dotted;
  while (true) {
    // Strip list indices ("a.b[3]" -> "a.b").
    const size_t bracket = key.find('[');
    if (bracket != std::string::npos) key = key.substr(0, bracket);
    const auto it = origins_.find(key);
    if (it != origins_.end()) return it->second;
    const size_t dot = key.rfind('.');
    if (dot == std::string::npos) return name_;
    key = key.substr(0, dot);
  }
}

std::string yaml_to_string(const YAML::Node& node) {
  YAML::Emitter out;
  out.SetIndent(2);
  out << node;
  return std::string(out.c_str()) + "\n";
}

std::string Config::to_yaml() const { return yaml_to_string(root_); }

void Config::save(const std::string& path) const {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  TRIG_CHECK(out.good(), path, "", "cannot write config");
  out << to_yaml();
  out.close();
  TRIG_CHECK(out.good(), path, "", "error while writing config");
}

}  // namespace trig
