#pragma once
// A safe unpickler for Python pickle protocols 2-5 (and the protocol-0/1 opcodes that such files
// still use). It never executes anything: GLOBAL / STACK_GLOBAL may only name globals the caller
// whitelists, and calling one (REDUCE, NEWOBJ) runs the caller's C++ handler, never Python.
// Used for the data.pkl of PyTorch zip checkpoints (torch_checkpoint.h) and, later, OpenScene's
// per-log pickles (whose numpy arrays a caller can rebuild from generic Objects: whitelist
// "numpy.core.multiarray._reconstruct" / "numpy.dtype" with object_handler() and read the
// Objects' args and BUILD state afterwards).
//
// Supported opcodes: PROTO FRAME STOP MARK POP POP_MARK DUP NONE NEWTRUE NEWFALSE INT BININT
// BININT1 BININT2 LONG1 LONG4 BINFLOAT BINUNICODE SHORT_BINUNICODE BINUNICODE8 BINBYTES
// SHORT_BINBYTES BINBYTES8 BYTEARRAY8 BINSTRING SHORT_BINSTRING EMPTY_LIST APPEND APPENDS LIST
// EMPTY_TUPLE TUPLE TUPLE1 TUPLE2 TUPLE3 EMPTY_DICT DICT SETITEM SETITEMS GLOBAL STACK_GLOBAL REDUCE
// NEWOBJ NEWOBJ_EX BUILD BINPUT LONG_BINPUT MEMOIZE BINGET LONG_BINGET BINPERSID. Anything else
// (sets, out-of-band buffers, text PUT/GET, EXT codes, ...) is an error naming the opcode byte and
// its offset.
//
// Every read is bounds-checked; truncation, stack underflow, a missing MARK, an undefined memo
// index, invalid UTF-8, an int beyond int64, unhashable dict keys, and exceeding the limits below
// are trig::Errors naming the file and the byte offset. Containers have Python's reference
// semantics (the memo shares them). Reference cycles are rejected: a list/dict/object may not be
// mutated once it is inside another value, which every acyclic pickle satisfies (Python writes a
// container's contents before using it), so values form a DAG whose nesting depth is bounded.

#include <ATen/core/Tensor.h>
#include <c10/core/Storage.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

namespace trig::io {

// A Python value as the unpickler builds it. Cheap to copy: containers, strings and objects are
// shared (like Python references); copying a PickleValue never copies its contents.
class PickleValue {
 public:
  enum class Kind : std::uint8_t {
    None, Bool, Int, Float, String, Bytes, List, Tuple, Dict,
    Global,   // a whitelisted reference module.name (e.g. a storage class passed as an argument)
    Object,   // an instance built by REDUCE/NEWOBJ through object_handler(): class + args + state
    Tensor,   // an at::Tensor made by a handler (torch checkpoints)
    Storage,  // an untyped storage + element type made by a persistent-id loader
  };
  using Items = std::vector<PickleValue>;
  using Pairs = std::vector<std::pair<PickleValue, PickleValue>>;  // dict items in insertion order

  PickleValue() = default;  // None
  static PickleValue boolean(bool v);
  static PickleValue integer(std::int64_t v);
  static PickleValue real(double v);
  static PickleValue string(std::string v);
  static PickleValue bytes(std::string v);
  static PickleValue list(Items items = {});
  static PickleValue tuple(Items items = {});
  static PickleValue dict(Pairs items = {});
  static PickleValue global(std::string module, std::string name);
  static PickleValue object(std::string module, std::string name, Items args);
  static PickleValue object(std::string module, std::string name, Items args, PickleValue kwargs);
  static PickleValue tensor(at::Tensor t);
  static PickleValue storage(c10::Storage storage, at::ScalarType dtype, std::string key);

  Kind kind() const { return kind_; }
  bool is(Kind k) const { return kind_ == k; }
  bool is_none() const { return kind_ == Kind::None; }
  // "dict", "int", ... (Object: "object <module.name>"), for error messages.
  std::string type_name() const;

  // Typed access. A wrong kind throws trig::Error without a file name (the unpickler adds the file
  // and offset to errors thrown by handlers; other callers should check kind() first).
  bool as_bool() const;
  std::int64_t as_int() const;  // Int, or Bool as 0/1
  double as_float() const;      // Float, or Int converted
  const std::string& as_string() const;
  const std::string& as_bytes() const;
  const Items& as_list() const;
  const Items& as_tuple() const;
  const Items& as_sequence() const;  // List or Tuple
  const Pairs& as_dict() const;
  const std::string& global_module() const;  // Global or Object
  const std::string& global_name() const;    // Global or Object
  std::string qualified_name() const;        // "module.name" of a Global or Object
  const Items& object_args() const;          // Object: the REDUCE/NEWOBJ arguments
  const PickleValue& object_kwargs() const;  // Object: NEWOBJ_EX keyword arguments (a dict) or None
  // Object or Dict: the BUILD state (e.g. a state dict's `_metadata` attribute dict), None if unset.
  const PickleValue& state() const;
  const at::Tensor& as_tensor() const;
  const c10::Storage& as_storage() const;
  at::ScalarType storage_dtype() const;
  const std::string& storage_key() const;

  // Dict lookup by string key; nullptr when absent (or not a dict).
  const PickleValue* find(std::string_view key) const;
  // Nesting depth: 0 for scalars, strings, globals, tensors; 1 + deepest child for containers.
  std::uint32_t depth() const;
  // Identity of shared values (two PickleValues are the same Python object).
  bool same_object(const PickleValue& other) const { return node_ != nullptr && node_ == other.node_; }
  // Short Python-like rendering for error messages, cut at about max_chars.
  std::string repr(std::size_t max_chars = 120) const;

 private:
  friend class Unpickler;
  struct Node;
  explicit PickleValue(Kind k) : kind_(k) {}
  Node& node() const;

  Kind kind_ = Kind::None;
  bool b_ = false;
  std::int64_t i_ = 0;
  double f_ = 0.0;
  std::shared_ptr<Node> node_;  // everything that is not a scalar
};

// What a whitelisted global does when called by REDUCE / NEWOBJ / NEWOBJ_EX: gets the global and
// the argument tuple (kwargs: a dict, None except for NEWOBJ_EX) and returns the value to push. It
// may throw trig::Error (file left empty; the unpickler adds file and offset).
using GlobalHandler = std::function<PickleValue(const PickleValue& global, const PickleValue& args, const PickleValue& kwargs)>;
// "module.name" -> handler. An entry with an empty handler may be referenced (pushed as a Global
// value, e.g. torch.FloatStorage inside a persistent id) but not called.
using GlobalTable = std::unordered_map<std::string, GlobalHandler>;
// BINPERSID: turns a persistent id (any value) into the object it stands for.
using PersistentLoader = std::function<PickleValue(const PickleValue& pid)>;

// Builds a generic Object of the global's class holding args (and kwargs); BUILD may add state.
GlobalHandler object_handler();
// Returns args[0] unchanged (for identity-like wrappers such as torch.jit._pickle.restore_type_tag).
GlobalHandler first_arg_handler();

// Guards against hostile input; the defaults are far above any real checkpoint or log pickle.
struct UnpickleLimits {
  std::size_t max_depth = 256;                // nesting of containers/objects
  std::size_t max_container_items = 1u << 26;  // items in one list/tuple/dict/stack segment
  std::size_t max_memo = 1u << 26;            // memo entries
};

struct UnpickleOptions {
  GlobalTable globals;
  PersistentLoader persistent_load;  // unset: BINPERSID is an error
  UnpickleLimits limits;
};

// Runs the pickle program in [data, data+size) and returns the value STOP pops. Bytes after STOP
// are ignored (as Python does). `file` names the source in errors.
PickleValue unpickle(const void* data, std::size_t size, const UnpickleOptions& options, const std::string& file);
inline PickleValue unpickle(std::string_view bytes, const UnpickleOptions& options, const std::string& file) {
  return unpickle(bytes.data(), bytes.size(), options, file);
}

}  // namespace trig::io
