#include "trig/io/pickle.h"

#include <ATen/ATen.h>

#include <cmath>
#include <cstring>
#include <new>
#include <sstream>

#include "trig/core/error.h"
#include "trig/core/utf8.h"

namespace trig::io {

// Everything that is not a scalar lives in one node type (shared, Python reference semantics).
struct PickleValue::Node {
  std::string text;  // String/Bytes payload; Global/Object: module; Storage: key
  std::string name;  // Global/Object: name
  Items items;       // List, Tuple; Object: args
  Pairs pairs;       // Dict
  std::unordered_multimap<std::size_t, std::size_t> index;  // Dict: key hash -> position (large dicts)
  PickleValue kwargs;  // Object (NEWOBJ_EX)
  PickleValue state;   // Object/Dict: BUILD state
  bool has_state = false;
  at::Tensor tensor;
  c10::Storage storage;
  at::ScalarType dtype = at::kByte;
  std::uint32_t depth = 0;  // containers: 1 + deepest child; leaves: 0
  bool sealed = false;      // inside another value: no more mutation (keeps values acyclic)
};

namespace {

const char* kind_name(PickleValue::Kind k) {
  using K = PickleValue::Kind;
  switch (k) {
    case K::None: return "None";
    case K::Bool: return "bool";
    case K::Int: return "int";
    case K::Float: return "float";
    case K::String: return "str";
    case K::Bytes: return "bytes";
    case K::List: return "list";
    case K::Tuple: return "tuple";
    case K::Dict: return "dict";
    case K::Global: return "global";
    case K::Object: return "object";
    case K::Tensor: return "tensor";
    case K::Storage: return "storage";
  }
  return "?";
}

[[noreturn]] void wrong_kind(const PickleValue& v, const char* wanted) {
  using K = PickleValue::Kind;
  const bool show = !v.is(K::None) && !v.is(K::Global) && !v.is(K::Object);  // their type name says it all
  TRIG_FAIL("", "", "expected ", wanted, ", got ", v.type_name(), show ? " " + v.repr(60) : std::string());
}

}  // namespace

// ---- PickleValue -----------------------------------------------------------------------------

PickleValue::Node& PickleValue::node() const { return *node_; }

PickleValue PickleValue::boolean(bool v) {
  PickleValue out(Kind::Bool);
  out.b_ = v;
  return out;
}
PickleValue PickleValue::integer(std::int64_t v) {
  PickleValue out(Kind::Int);
  out.i_ = v;
  return out;
}
PickleValue PickleValue::real(double v) {
  PickleValue out(Kind::Float);
  out.f_ = v;
  return out;
}
PickleValue PickleValue::string(std::string v) {
  PickleValue out(Kind::String);
  out.node_ = std::make_shared<Node>();
  out.node_->text = std::move(v);
  return out;
}
PickleValue PickleValue::bytes(std::string v) {
  PickleValue out = string(std::move(v));
  out.kind_ = Kind::Bytes;
  return out;
}

namespace {
std::uint32_t depth_of_items(const PickleValue::Items& items) {
  std::uint32_t d = 1;
  for (const auto& v : items) d = std::max(d, v.depth() + 1);
  return d;
}
}  // namespace

std::uint32_t PickleValue::depth() const { return node_ ? node_->depth : 0; }

PickleValue PickleValue::list(Items items) {
  PickleValue out(Kind::List);
  out.node_ = std::make_shared<Node>();
  out.node_->items = std::move(items);
  out.node_->depth = depth_of_items(out.node_->items);
  return out;
}
PickleValue PickleValue::tuple(Items items) {
  PickleValue out = list(std::move(items));
  out.kind_ = Kind::Tuple;
  return out;
}
PickleValue PickleValue::dict(Pairs items) {
  PickleValue out(Kind::Dict);
  out.node_ = std::make_shared<Node>();
  out.node_->depth = 1;
  for (auto& [k, v] : items) {
    out.node_->depth = std::max({out.node_->depth, k.depth() + 1, v.depth() + 1});
  }
  out.node_->pairs = std::move(items);
  return out;
}
PickleValue PickleValue::global(std::string module, std::string name) {
  PickleValue out(Kind::Global);
  out.node_ = std::make_shared<Node>();
  out.node_->text = std::move(module);
  out.node_->name = std::move(name);
  return out;
}
PickleValue PickleValue::object(std::string module, std::string name, Items args) {
  return object(std::move(module), std::move(name), std::move(args), PickleValue());
}
PickleValue PickleValue::object(std::string module, std::string name, Items args, PickleValue kwargs) {
  PickleValue out(Kind::Object);
  out.node_ = std::make_shared<Node>();
  out.node_->text = std::move(module);
  out.node_->name = std::move(name);
  out.node_->items = std::move(args);
  out.node_->depth = std::max(depth_of_items(out.node_->items), kwargs.depth() + 1);
  out.node_->kwargs = std::move(kwargs);
  return out;
}
PickleValue PickleValue::tensor(at::Tensor t) {
  PickleValue out(Kind::Tensor);
  out.node_ = std::make_shared<Node>();
  out.node_->tensor = std::move(t);
  return out;
}
PickleValue PickleValue::storage(c10::Storage storage, at::ScalarType dtype, std::string key) {
  PickleValue out(Kind::Storage);
  out.node_ = std::make_shared<Node>();
  out.node_->storage = std::move(storage);
  out.node_->dtype = dtype;
  out.node_->text = std::move(key);
  return out;
}

std::string PickleValue::type_name() const {
  if (kind_ == Kind::Object) return "object " + qualified_name();
  return kind_name(kind_);
}

bool PickleValue::as_bool() const {
  if (kind_ != Kind::Bool) wrong_kind(*this, "bool");
  return b_;
}
std::int64_t PickleValue::as_int() const {
  if (kind_ == Kind::Bool) return b_ ? 1 : 0;
  if (kind_ != Kind::Int) wrong_kind(*this, "int");
  return i_;
}
double PickleValue::as_float() const {
  if (kind_ == Kind::Int) return static_cast<double>(i_);
  if (kind_ != Kind::Float) wrong_kind(*this, "float");
  return f_;
}
const std::string& PickleValue::as_string() const {
  if (kind_ != Kind::String) wrong_kind(*this, "str");
  return node_->text;
}
const std::string& PickleValue::as_bytes() const {
  if (kind_ != Kind::Bytes) wrong_kind(*this, "bytes");
  return node_->text;
}
const PickleValue::Items& PickleValue::as_list() const {
  if (kind_ != Kind::List) wrong_kind(*this, "list");
  return node_->items;
}
const PickleValue::Items& PickleValue::as_tuple() const {
  if (kind_ != Kind::Tuple) wrong_kind(*this, "tuple");
  return node_->items;
}
const PickleValue::Items& PickleValue::as_sequence() const {
  if (kind_ != Kind::Tuple && kind_ != Kind::List) wrong_kind(*this, "tuple or list");
  return node_->items;
}
const PickleValue::Pairs& PickleValue::as_dict() const {
  if (kind_ != Kind::Dict) wrong_kind(*this, "dict");
  return node_->pairs;
}
const std::string& PickleValue::global_module() const {
  if (kind_ != Kind::Global && kind_ != Kind::Object) wrong_kind(*this, "global or object");
  return node_->text;
}
const std::string& PickleValue::global_name() const {
  if (kind_ != Kind::Global && kind_ != Kind::Object) wrong_kind(*this, "global or object");
  return node_->name;
}
std::string PickleValue::qualified_name() const { return global_module() + "." + global_name(); }
const PickleValue::Items& PickleValue::object_args() const {
  if (kind_ != Kind::Object) wrong_kind(*this, "object");
  return node_->items;
}
const PickleValue& PickleValue::object_kwargs() const {
  if (kind_ != Kind::Object) wrong_kind(*this, "object");
  return node_->kwargs;
}
const PickleValue& PickleValue::state() const {
  if (kind_ != Kind::Object && kind_ != Kind::Dict) wrong_kind(*this, "object or dict");
  return node_->state;
}
const at::Tensor& PickleValue::as_tensor() const {
  if (kind_ != Kind::Tensor) wrong_kind(*this, "tensor");
  return node_->tensor;
}
const c10::Storage& PickleValue::as_storage() const {
  if (kind_ != Kind::Storage) wrong_kind(*this, "storage");
  return node_->storage;
}
at::ScalarType PickleValue::storage_dtype() const {
  if (kind_ != Kind::Storage) wrong_kind(*this, "storage");
  return node_->dtype;
}
const std::string& PickleValue::storage_key() const {
  if (kind_ != Kind::Storage) wrong_kind(*this, "storage");
  return node_->text;
}

const PickleValue* PickleValue::find(std::string_view key) const {
  if (kind_ != Kind::Dict) return nullptr;
  for (const auto& [k, v] : node_->pairs) {
    if (k.kind_ == Kind::String && k.node_->text == key) return &v;
  }
  return nullptr;
}

namespace {

void repr_into(const PickleValue& v, std::string& out, std::size_t max_chars, int depth) {
  using K = PickleValue::Kind;
  if (out.size() > max_chars) return;
  if (depth > 8) {
    out += "...";
    return;
  }
  switch (v.kind()) {
    case K::None: out += "None"; break;
    case K::Bool: out += v.as_bool() ? "True" : "False"; break;
    case K::Int: out += std::to_string(v.as_int()); break;
    case K::Float: {
      std::ostringstream os;
      os << v.as_float();
      out += os.str();
      break;
    }
    case K::String: out += "'" + v.as_string().substr(0, max_chars) + "'"; break;
    case K::Bytes: out += "b<" + std::to_string(v.as_bytes().size()) + " bytes>"; break;
    case K::List:
    case K::Tuple: {
      const bool list = v.kind() == K::List;
      out += list ? "[" : "(";
      bool first = true;
      for (const auto& item : v.as_sequence()) {
        if (out.size() > max_chars) break;
        if (!first) out += ", ";
        first = false;
        repr_into(item, out, max_chars, depth + 1);
      }
      out += list ? "]" : ")";
      break;
    }
    case K::Dict: {
      out += "{";
      bool first = true;
      for (const auto& [k, item] : v.as_dict()) {
        if (out.size() > max_chars) break;
        if (!first) out += ", ";
        first = false;
        repr_into(k, out, max_chars, depth + 1);
        out += ": ";
        repr_into(item, out, max_chars, depth + 1);
      }
      out += "}";
      break;
    }
    case K::Global: out += v.qualified_name(); break;
    case K::Object: out += "<" + v.qualified_name() + " object>"; break;
    case K::Tensor: {
      std::ostringstream os;
      os << "tensor(" << v.as_tensor().sizes() << ", " << v.as_tensor().scalar_type() << ")";
      out += os.str();
      break;
    }
    case K::Storage: out += "storage('" + v.storage_key() + "')"; break;
  }
}

}  // namespace

std::string PickleValue::repr(std::size_t max_chars) const {
  std::string out;
  repr_into(*this, out, max_chars, 0);
  if (out.size() > max_chars) out = out.substr(0, max_chars) + "...";
  return out;
}

GlobalHandler object_handler() {
  return [](const PickleValue& global, const PickleValue& args, const PickleValue& kwargs) {
    return PickleValue::object(global.global_module(), global.global_name(), args.as_tuple(), kwargs);
  };
}

GlobalHandler first_arg_handler() {
  return [](const PickleValue& global, const PickleValue& args, const PickleValue&) {
    const auto& a = args.as_tuple();
    if (a.empty()) TRIG_FAIL("", "", global.qualified_name(), " expects at least one argument");
    return a[0];
  };
}

// ---- Unpickler -------------------------------------------------------------------------------

class Unpickler {
 public:
  Unpickler(const std::uint8_t* data, std::size_t size, const UnpickleOptions& options, const std::string& file)
      : p_(data), n_(size), opt_(options), file_(file) {}

  PickleValue run();

 private:
  using K = PickleValue::Kind;
  using Node = PickleValue::Node;

  template <class... Args>
  [[noreturn]] void fail(std::size_t offset, const Args&... args) const {
    throw trig::Error(file_, "offset " + std::to_string(offset), detail::cat(args...));
  }

  // -- reading (bounds-checked) --
  void need(std::size_t k, const char* what) const {
    if (k > n_ - pos_) fail(pos_, "truncated pickle: ", what, " needs ", k, " bytes, ", n_ - pos_, " left");
  }
  std::uint64_t read_le(std::size_t k, const char* what) {
    need(k, what);
    std::uint64_t v = 0;
    for (std::size_t i = 0; i < k; ++i) v |= static_cast<std::uint64_t>(p_[pos_ + i]) << (8 * i);
    pos_ += k;
    return v;
  }
  std::string take(std::uint64_t k, const char* what) {
    if (k > n_ - pos_) fail(pos_, "truncated pickle: ", what, " of ", k, " bytes, ", n_ - pos_, " left");
    std::string s(reinterpret_cast<const char*>(p_ + pos_), static_cast<std::size_t>(k));
    pos_ += static_cast<std::size_t>(k);
    return s;
  }
  std::string line(const char* what) {
    const void* nl = std::memchr(p_ + pos_, '\n', n_ - pos_);
    if (nl == nullptr) fail(pos_, "truncated pickle: ", what, " has no terminating newline");
    const std::size_t len = static_cast<const std::uint8_t*>(nl) - (p_ + pos_);
    std::string s(reinterpret_cast<const char*>(p_ + pos_), len);
    pos_ += len + 1;
    return s;
  }
  std::string utf8(std::string s, std::size_t at) const;
  std::int64_t decode_long(const std::string& bytes) const;
  std::int64_t parse_int_line(const std::string& s) const;

  // -- stack --
  std::size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  PickleValue pop() {
    if (stack_.size() <= floor()) fail(op_, "stack underflow (opcode needs a value the stack does not hold)");
    PickleValue v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  PickleValue& top() {
    if (stack_.size() <= floor()) fail(op_, "stack underflow (opcode needs a value the stack does not hold)");
    return stack_.back();
  }
  PickleValue::Items pop_mark() {
    if (marks_.empty()) fail(op_, "missing MARK (opcode needs a MARK on the stack)");
    const std::size_t m = marks_.back();
    marks_.pop_back();
    check_items(stack_.size() - m);
    PickleValue::Items items(std::make_move_iterator(stack_.begin() + static_cast<std::ptrdiff_t>(m)),
                             std::make_move_iterator(stack_.end()));
    stack_.resize(m);
    return items;
  }
  void push(PickleValue v) { stack_.push_back(std::move(v)); }

  // -- values --
  void check_items(std::size_t n) const {
    if (n > opt_.limits.max_container_items) fail(op_, "container of ", n, " items exceeds the limit of ", opt_.limits.max_container_items);
  }
  void grow_depth(Node& n, const PickleValue& child) const {
    const std::uint32_t d = child.depth() + 1;
    if (d > opt_.limits.max_depth) fail(op_, "nesting deeper than the limit of ", opt_.limits.max_depth);
    n.depth = std::max(n.depth, d);
  }
  static void seal(const PickleValue& v) {
    if (v.node_) v.node_->sealed = true;
  }
  // The target of APPEND/SETITEM/BUILD must be a fresh container (see the header: no cycles).
  Node& mutable_target(PickleValue& target, K kind, const char* opname, std::initializer_list<const PickleValue*> values) {
    if (target.kind() != kind && !(kind == K::Object && target.kind() == K::Dict)) {
      fail(op_, opname, " needs a ", kind_name(kind), " under its arguments, got ", target.type_name());
    }
    for (const PickleValue* v : values) {
      if (target.node_->sealed || v->same_object(target)) {
        fail(op_, opname, " would modify a ", target.type_name(),
             " that is already referenced by another value (recursive structures are not supported)");
      }
    }
    return *target.node_;
  }
  PickleValue make_sequence(K kind, PickleValue::Items items) {
    check_items(items.size());
    PickleValue out(kind);
    out.node_ = std::make_shared<Node>();
    out.node_->depth = 1;
    for (const auto& v : items) {
      grow_depth(*out.node_, v);
      seal(v);
    }
    out.node_->items = std::move(items);
    return out;
  }
  void append(PickleValue& list, PickleValue v) {
    Node& n = mutable_target(list, K::List, "APPEND", {&v});
    check_items(n.items.size() + 1);
    grow_depth(n, v);
    seal(v);
    n.items.push_back(std::move(v));
  }
  void setitem(PickleValue& dict, PickleValue k, PickleValue v);
  std::size_t hash_key(const PickleValue& k, int depth) const;
  bool keys_equal(const PickleValue& a, const PickleValue& b) const;

  PickleValue call(const PickleValue& callable, PickleValue args, PickleValue kwargs, const char* opname);

  const std::uint8_t* p_;
  std::size_t n_;
  std::size_t pos_ = 0;
  std::size_t op_ = 0;  // offset of the opcode being run
  const UnpickleOptions& opt_;
  const std::string& file_;
  std::vector<PickleValue> stack_;
  std::vector<std::size_t> marks_;
  std::unordered_map<std::uint64_t, PickleValue> memo_;
};

std::string Unpickler::utf8(std::string s, std::size_t at) const {
  // Surrogates are allowed, as Python's 'surrogatepass' does for pickles.
  for (std::size_t i = 0; i < s.size();) {
    const ::trig::utf8::Step step = ::trig::utf8::decode(s, i);
    if (step.error) fail(at, "invalid UTF-8 in string: ", step.error, " at position ", step.error_at);
    i += step.length;
  }
  return s;
}

std::int64_t Unpickler::decode_long(const std::string& bytes) const {
  // Little-endian two's complement of any length; it must fit in int64.
  const std::size_t n = bytes.size();
  if (n == 0) return 0;
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  const bool negative = (b[n - 1] & 0x80) != 0;
  const unsigned char ext = negative ? 0xFF : 0x00;
  if (n > 8) {
    for (std::size_t i = 8; i < n; ++i) {
      if (b[i] != ext) fail(op_, "integer of ", n, " bytes does not fit in int64");
    }
    if (((b[7] & 0x80) != 0) != negative) fail(op_, "integer of ", n, " bytes does not fit in int64");
  }
  std::uint64_t u = 0;
  for (std::size_t i = 0; i < 8; ++i) {
    const std::uint64_t byte = i < n ? b[i] : ext;
    u |= byte << (8 * i);
  }
  std::int64_t v = 0;
  std::memcpy(&v, &u, sizeof v);  // two's complement reinterpretation without signed overflow
  return v;
}

std::int64_t Unpickler::parse_int_line(const std::string& s) const {
  std::size_t i = 0;
  bool negative = false;
  if (i < s.size() && (s[i] == '-' || s[i] == '+')) negative = s[i++] == '-';
  if (i == s.size()) fail(op_, "INT: not a decimal integer: '", s.substr(0, 40), "'");
  std::uint64_t mag = 0;
  const std::uint64_t limit = negative ? std::uint64_t{1} << 63 : (std::uint64_t{1} << 63) - 1;
  for (; i < s.size(); ++i) {
    if (s[i] < '0' || s[i] > '9') fail(op_, "INT: not a decimal integer: '", s.substr(0, 40), "'");
    const std::uint64_t digit = static_cast<std::uint64_t>(s[i] - '0');
    if (mag > (limit - digit) / 10) fail(op_, "INT: '", s.substr(0, 40), "' does not fit in int64");
    mag = mag * 10 + digit;
  }
  if (!negative) return static_cast<std::int64_t>(mag);
  std::uint64_t u = ~mag + 1;  // two's complement negation in unsigned arithmetic
  std::int64_t v = 0;
  std::memcpy(&v, &u, sizeof v);
  return v;
}

std::size_t Unpickler::hash_key(const PickleValue& k, int depth) const {
  switch (k.kind()) {
    case K::None: return 0x9e3779b9u;
    case K::Bool: return k.as_bool() ? 1 : 2;
    case K::Int: return std::hash<std::int64_t>()(k.as_int());
    case K::Float: return std::hash<double>()(k.as_float());
    case K::String:
    case K::Bytes: return std::hash<std::string>()(k.node_->text) ^ static_cast<std::size_t>(k.kind());
    case K::Global: return std::hash<std::string>()(k.node_->text + "." + k.node_->name);
    case K::Tuple: {
      std::size_t h = 0x345678;
      for (const auto& item : k.node_->items) h = h * 1000003u ^ hash_key(item, depth + 1);
      return h;
    }
    default: fail(op_, "unhashable dict key of type ", k.type_name());
  }
}

bool Unpickler::keys_equal(const PickleValue& a, const PickleValue& b) const {
  if (a.kind() != b.kind()) return false;
  switch (a.kind()) {
    case K::None: return true;
    case K::Bool: return a.as_bool() == b.as_bool();
    case K::Int: return a.as_int() == b.as_int();
    case K::Float: return a.as_float() == b.as_float();
    case K::String:
    case K::Bytes: return a.node_->text == b.node_->text;
    case K::Global: return a.node_->text == b.node_->text && a.node_->name == b.node_->name;
    case K::Tuple: {
      const auto& x = a.node_->items;
      const auto& y = b.node_->items;
      if (x.size() != y.size()) return false;
      for (std::size_t i = 0; i < x.size(); ++i) {
        if (!keys_equal(x[i], y[i])) return false;
      }
      return true;
    }
    default: return false;
  }
}

void Unpickler::setitem(PickleValue& dict, PickleValue k, PickleValue v) {
  Node& n = mutable_target(dict, K::Dict, "SETITEM", {&k, &v});
  const std::size_t h = hash_key(k, 0);
  grow_depth(n, k);
  grow_depth(n, v);
  seal(k);
  seal(v);
  // Small dicts: linear search; larger ones get a hash index (hostile inputs stay O(n)).
  constexpr std::size_t kLinear = 16;
  if (n.index.empty() && n.pairs.size() >= kLinear) {
    for (std::size_t i = 0; i < n.pairs.size(); ++i) n.index.emplace(hash_key(n.pairs[i].first, 0), i);
  }
  if (n.index.empty()) {
    for (auto& [key, value] : n.pairs) {
      if (keys_equal(key, k)) {
        value = std::move(v);  // Python: a repeated key replaces the value, keeps the position
        return;
      }
    }
  } else {
    const auto range = n.index.equal_range(h);
    for (auto it = range.first; it != range.second; ++it) {
      if (keys_equal(n.pairs[it->second].first, k)) {
        n.pairs[it->second].second = std::move(v);
        return;
      }
    }
    n.index.emplace(h, n.pairs.size());
  }
  check_items(n.pairs.size() + 1);
  n.pairs.emplace_back(std::move(k), std::move(v));
}

PickleValue Unpickler::call(const PickleValue& callable, PickleValue args, PickleValue kwargs, const char* opname) {
  if (callable.kind() != K::Global) fail(op_, opname, " needs a global to call, got ", callable.type_name());
  if (args.kind() != K::Tuple) fail(op_, opname, " needs an argument tuple, got ", args.type_name());
  if (!kwargs.is_none() && kwargs.kind() != K::Dict) fail(op_, opname, " needs a keyword dict, got ", kwargs.type_name());
  const std::string qualified = callable.qualified_name();
  const auto it = opt_.globals.find(qualified);
  if (it == opt_.globals.end() || !it->second) {
    fail(op_, opname, ": global '", qualified, "' may be referenced but not called");
  }
  seal(args);
  seal(kwargs);
  PickleValue out;
  try {
    out = it->second(callable, args, kwargs);
  } catch (const trig::Error& e) {
    if (!e.file().empty()) throw;
    fail(op_, qualified, ": ", e.reason());
  } catch (const c10::Error& e) {
    fail(op_, qualified, ": ", e.what_without_backtrace());
  }
  if (out.depth() > opt_.limits.max_depth) fail(op_, "nesting deeper than the limit of ", opt_.limits.max_depth);
  return out;
}

PickleValue Unpickler::run() {
  while (true) {
    op_ = pos_;
    if (pos_ >= n_) fail(pos_, "truncated pickle: reached the end without a STOP opcode");
    const std::uint8_t code = p_[pos_++];
    switch (code) {
      case 0x80: {  // PROTO
        const auto v = read_le(1, "PROTO");
        if (v > 5) fail(op_, "unsupported pickle protocol ", v, " (2-5 are supported)");
        break;
      }
      case 0x95: {  // FRAME: a length hint; the opcodes inside are read as usual
        const auto len = read_le(8, "FRAME");
        if (len > n_ - pos_) fail(op_, "truncated pickle: FRAME of ", len, " bytes, ", n_ - pos_, " left");
        break;
      }
      case '.':  // STOP
        return pop();
      case '(':  // MARK
        marks_.push_back(stack_.size());
        break;
      case '0':  // POP (Python: an empty segment pops the MARK instead)
        if (stack_.size() > floor()) {
          stack_.pop_back();
        } else if (!marks_.empty()) {
          pop_mark();
        } else {
          fail(op_, "stack underflow (POP on an empty stack)");
        }
        break;
      case '1':  // POP_MARK
        pop_mark();
        break;
      case '2': {  // DUP
        PickleValue v = top();
        push(std::move(v));
        break;
      }
      case 'N': push(PickleValue()); break;
      case 0x88: push(PickleValue::boolean(true)); break;
      case 0x89: push(PickleValue::boolean(false)); break;
      case 'I': {  // INT (protocol 0; "01"/"00" are True/False)
        const std::string s = line("INT");
        if (s == "01" || s == "00") {
          push(PickleValue::boolean(s == "01"));
        } else {
          push(PickleValue::integer(parse_int_line(s)));
        }
        break;
      }
      case 'J': {  // BININT: signed 32-bit
        const auto u = static_cast<std::uint32_t>(read_le(4, "BININT"));
        std::int32_t v = 0;
        std::memcpy(&v, &u, sizeof v);
        push(PickleValue::integer(v));
        break;
      }
      case 'K': push(PickleValue::integer(static_cast<std::int64_t>(read_le(1, "BININT1")))); break;
      case 'M': push(PickleValue::integer(static_cast<std::int64_t>(read_le(2, "BININT2")))); break;
      case 0x8a: {  // LONG1
        const auto n = read_le(1, "LONG1");
        push(PickleValue::integer(decode_long(take(n, "LONG1"))));
        break;
      }
      case 0x8b: {  // LONG4 (length is a signed 32-bit int)
        const auto n = static_cast<std::uint32_t>(read_le(4, "LONG4"));
        if (n > 0x7FFFFFFFu) fail(op_, "LONG4 with negative length");
        push(PickleValue::integer(decode_long(take(n, "LONG4"))));
        break;
      }
      case 'G': {  // BINFLOAT: big-endian IEEE double
        need(8, "BINFLOAT");
        std::uint64_t u = 0;
        for (int i = 0; i < 8; ++i) u = (u << 8) | p_[pos_ + i];
        pos_ += 8;
        double d = 0;
        std::memcpy(&d, &u, sizeof d);
        push(PickleValue::real(d));
        break;
      }
      case 'X':  // BINUNICODE
      case 0x8c:  // SHORT_BINUNICODE
      case 0x8d: {  // BINUNICODE8
        const std::size_t width = code == 'X' ? 4 : code == 0x8c ? 1 : 8;
        const auto len = read_le(width, "string length");
        const std::size_t at = pos_;
        push(PickleValue::string(utf8(take(len, "string"), at)));
        break;
      }
      case 'T':  // BINSTRING (signed 32-bit length)
      case 'U': {  // SHORT_BINSTRING
        std::uint64_t len = read_le(code == 'T' ? 4 : 1, "string length");
        if (code == 'T' && len > 0x7FFFFFFFu) fail(op_, "BINSTRING with negative length");
        const std::size_t at = pos_;
        push(PickleValue::string(utf8(take(len, "string"), at)));
        break;
      }
      case 'B':  // BINBYTES
      case 'C':  // SHORT_BINBYTES
      case 0x8e:  // BINBYTES8
      case 0x96: {  // BYTEARRAY8 (kept as bytes)
        const std::size_t width = code == 'B' ? 4 : code == 'C' ? 1 : 8;
        const auto len = read_le(width, "bytes length");
        push(PickleValue::bytes(take(len, "bytes")));
        break;
      }
      case ']': push(PickleValue::list()); break;
      case 'a': {  // APPEND
        PickleValue v = pop();
        append(top(), std::move(v));
        break;
      }
      case 'e': {  // APPENDS
        PickleValue::Items items = pop_mark();
        PickleValue& list = top();
        for (auto& v : items) append(list, std::move(v));
        break;
      }
      case 'l': push(make_sequence(K::List, pop_mark())); break;
      case ')': push(make_sequence(K::Tuple, {})); break;
      case 't': push(make_sequence(K::Tuple, pop_mark())); break;
      case 0x85:
      case 0x86:
      case 0x87: {  // TUPLE1..3
        const std::size_t k = code - 0x84u;
        if (stack_.size() < floor() + k) fail(op_, "stack underflow (TUPLE", k, " needs ", k, " values)");
        PickleValue::Items items(std::make_move_iterator(stack_.end() - static_cast<std::ptrdiff_t>(k)),
                                 std::make_move_iterator(stack_.end()));
        stack_.resize(stack_.size() - k);
        push(make_sequence(K::Tuple, std::move(items)));
        break;
      }
      case '}': push(PickleValue::dict()); break;
      case 'd':  // DICT
      case 'u': {  // SETITEMS
        PickleValue::Items items = pop_mark();
        if (items.size() % 2 != 0) fail(op_, code == 'd' ? "DICT" : "SETITEMS", " with an odd number of items");
        if (code == 'd') push(PickleValue::dict());
        PickleValue& dict = top();
        for (std::size_t i = 0; i < items.size(); i += 2) setitem(dict, std::move(items[i]), std::move(items[i + 1]));
        break;
      }
      case 's': {  // SETITEM
        PickleValue v = pop();
        PickleValue k = pop();
        setitem(top(), std::move(k), std::move(v));
        break;
      }
      case 'c':  // GLOBAL "module\nname\n"
      case 0x93: {  // STACK_GLOBAL
        std::string module, name;
        if (code == 'c') {
          module = utf8(line("GLOBAL module"), op_);
          name = utf8(line("GLOBAL name"), op_);
        } else {
          PickleValue n = pop();
          PickleValue m = pop();
          if (n.kind() != K::String || m.kind() != K::String) fail(op_, "STACK_GLOBAL needs two strings");
          module = m.as_string();
          name = n.as_string();
        }
        const std::string qualified = module + "." + name;
        if (opt_.globals.count(qualified) == 0) {
          fail(op_, "global '", qualified, "' is not allowed (not in the whitelist of safe globals; nothing was executed)");
        }
        push(PickleValue::global(std::move(module), std::move(name)));
        break;
      }
      case 'R': {  // REDUCE
        PickleValue args = pop();
        PickleValue callable = pop();
        push(call(callable, std::move(args), PickleValue(), "REDUCE"));
        break;
      }
      case 0x81: {  // NEWOBJ
        PickleValue args = pop();
        PickleValue cls = pop();
        push(call(cls, std::move(args), PickleValue(), "NEWOBJ"));
        break;
      }
      case 0x92: {  // NEWOBJ_EX
        PickleValue kwargs = pop();
        PickleValue args = pop();
        PickleValue cls = pop();
        push(call(cls, std::move(args), std::move(kwargs), "NEWOBJ_EX"));
        break;
      }
      case 'b': {  // BUILD
        PickleValue state = pop();
        PickleValue& target = top();
        Node& n = mutable_target(target, K::Object, "BUILD", {&state});
        if (n.has_state) fail(op_, "BUILD applied twice to the same ", target.type_name());
        grow_depth(n, state);
        seal(state);
        n.state = std::move(state);
        n.has_state = true;
        break;
      }
      case 'q':  // BINPUT
      case 'r':  // LONG_BINPUT
      case 0x94: {  // MEMOIZE
        const std::uint64_t idx = code == 'q' ? read_le(1, "BINPUT") : code == 'r' ? read_le(4, "LONG_BINPUT") : memo_.size();
        if (memo_.count(idx) == 0 && memo_.size() >= opt_.limits.max_memo) fail(op_, "memo exceeds the limit of ", opt_.limits.max_memo, " entries");
        memo_[idx] = top();
        break;
      }
      case 'h':  // BINGET
      case 'j': {  // LONG_BINGET
        const std::uint64_t idx = read_le(code == 'h' ? 1 : 4, "BINGET");
        const auto it = memo_.find(idx);
        if (it == memo_.end()) fail(op_, "bad memo index ", idx, " (never stored)");
        push(it->second);
        break;
      }
      case 'Q': {  // BINPERSID
        PickleValue pid = pop();
        if (!opt_.persistent_load) fail(op_, "persistent id ", pid.repr(80), " but no persistent-id loader was given");
        seal(pid);
        try {
          push(opt_.persistent_load(pid));
        } catch (const trig::Error& e) {
          if (!e.file().empty()) throw;
          fail(op_, "persistent id ", pid.repr(80), ": ", e.reason());
        }
        break;
      }
      default: {
        std::ostringstream os;
        os << "unknown or unsupported opcode 0x" << std::hex << static_cast<int>(code);
        if (code >= 0x20 && code < 0x7f) os << " ('" << static_cast<char>(code) << "')";
        fail(op_, os.str());
      }
    }
  }
}

PickleValue unpickle(const void* data, std::size_t size, const UnpickleOptions& options, const std::string& file) {
  if (data == nullptr && size != 0) TRIG_FAIL(file, "", "null pickle buffer");
  static const std::uint8_t kEmpty = 0;
  Unpickler u(data ? static_cast<const std::uint8_t*>(data) : &kEmpty, size, options, file);
  try {
    return u.run();
  } catch (const trig::Error& e) {
    if (!e.file().empty()) throw;
    TRIG_FAIL(file, e.field(), e.reason());
  } catch (const c10::Error& e) {
    TRIG_FAIL(file, "", "while unpickling: ", e.what_without_backtrace());
  } catch (const std::bad_alloc&) {
    TRIG_FAIL(file, "", "out of memory while unpickling");
  } catch (const std::exception& e) {
    TRIG_FAIL(file, "", "while unpickling: ", e.what());
  }
}

}  // namespace trig::io
