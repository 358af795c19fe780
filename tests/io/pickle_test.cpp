// The safe unpickler, on byte strings written by CPython's pickle module (protocols 2 and 5; the
// literals were produced with pickle.dumps and checked with pickletools) and on hand-built ones.
#include "trig/io/pickle.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>

#include "tests/support/shared_data.h"
#include "trig/core/error.h"

namespace trig::io {
namespace {

using K = PickleValue::Kind;

// A byte string literal with embedded NULs.
template <std::size_t N>
std::string bytes(const char (&s)[N]) {
  return std::string(s, N - 1);
}

const std::string kFile = "test.pkl";

PickleValue load(const std::string& data, const UnpickleOptions& options = {}) {
  return unpickle(data, options, kFile);
}

// Expects a trig::Error naming kFile and containing `word`.
void expect_error(const std::string& data, const std::string& word, const UnpickleOptions& options = {}) {
  try {
    load(data, options);
    ADD_FAILURE() << "expected a trig::Error containing '" << word << "'";
  } catch (const trig::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(kFile), std::string::npos) << what;
    EXPECT_NE(what.find(word), std::string::npos) << "missing '" << word << "' in: " << what;
  }
}

// pickle.dumps({'a': [1, -2, 300, 70000, 2**40, -2**40, 2**63-1, -2**63, 2.5, True, False, None],
//               'b': ('héllo', '€𝄞'), 'c': {1: 'one', (2, 'x'): 'pair'}}, protocol=2)
const std::string kProtocol2 = bytes(
    "\x80\x02}q\x00(X\x01\x00\x00\x00"
    "aq\x01]q\x02(K\x01J\xfe\xff\xff\xffM,\x01Jp\x11\x01\x00\x8a\x06\x00\x00\x00\x00\x00\x01\x8a\x06\x00\x00\x00\x00\x00"
    "\xff\x8a\x08\xff\xff\xff\xff\xff\xff\xff\x7f\x8a\x08\x00\x00\x00\x00\x00\x00\x00\x80G@\x04\x00\x00\x00\x00\x00\x00"
    "\x88\x89NeX\x01\x00\x00\x00"
    "bq\x03X\x06\x00\x00\x00h\xc3\xa9lloq\x04X\x07\x00\x00\x00\xe2\x82\xac\xf0\x9d\x84\x9eq\x05\x86q\x06X\x01\x00\x00\x00"
    "cq\x07}q\x08(K\x01X\x03\x00\x00\x00oneq\x09K\x02X\x01\x00\x00\x00xq\x0a\x86q\x0bX\x04\x00\x00\x00pairq\x0cuu.");

// s = [7]; pickle.dumps({'p': s, 'q': s, 'od': OrderedDict([('x', 1), ('y', [1.5, 'z'])]),
//                        'b': b'\x00\x01\xff'}, protocol=5)   (FRAME, MEMOIZE, STACK_GLOBAL)
const std::string kProtocol5 = bytes(
    "\x80\x05\x95"
    "a\x00\x00\x00\x00\x00\x00\x00}\x94(\x8c\x01p\x94]\x94K\x07"
    "a\x8c\x01q\x94h\x02\x8c\x02od\x94\x8c\x0b"
    "collections\x94\x8c\x0bOrderedDict\x94\x93\x94)R\x94(\x8c\x01x\x94K\x01\x8c\x01y\x94]\x94(G?\xf8\x00\x00\x00\x00\x00"
    "\x00\x8c\x01z\x94"
    "eu\x8c\x01"
    "b\x94"
    "C\x03\x00\x01\xff\x94u.");

// class P: pass; o = P(); o.x = 1; pickle.dumps(o, protocol=2) and protocol=4
const std::string kObject2 = bytes("\x80\x02" "c__main__\x0aP\x0aq\x00)\x81q\x01}q\x02X\x01\x00\x00\x00xq\x03K\x01sb.");
const std::string kObject4 = bytes(
    "\x80\x04\x95\x1f\x00\x00\x00\x00\x00\x00\x00\x8c\x08__main__\x94\x8c\x01P\x94\x93\x94)\x81\x94}\x94\x8c\x01x\x94K\x01sb.");

PickleValue dict_get(const PickleValue& d, const std::string& key) {
  const PickleValue* v = d.find(key);
  EXPECT_NE(v, nullptr) << key;
  return v ? *v : PickleValue();
}

TEST(Pickle, Protocol2Values) {
  const PickleValue root = load(kProtocol2);
  ASSERT_TRUE(root.is(K::Dict));
  ASSERT_EQ(root.as_dict().size(), 3u);
  const auto& a = dict_get(root, "a").as_list();
  ASSERT_EQ(a.size(), 12u);
  EXPECT_EQ(a[0].as_int(), 1);
  EXPECT_EQ(a[1].as_int(), -2);
  EXPECT_EQ(a[2].as_int(), 300);
  EXPECT_EQ(a[3].as_int(), 70000);
  EXPECT_EQ(a[4].as_int(), int64_t{1} << 40);
  EXPECT_EQ(a[5].as_int(), -(int64_t{1} << 40));
  EXPECT_EQ(a[6].as_int(), std::numeric_limits<int64_t>::max());
  EXPECT_EQ(a[7].as_int(), std::numeric_limits<int64_t>::min());
  EXPECT_EQ(a[8].as_float(), 2.5);
  EXPECT_TRUE(a[9].is(K::Bool) && a[9].as_bool());
  EXPECT_TRUE(a[10].is(K::Bool) && !a[10].as_bool());
  EXPECT_TRUE(a[11].is_none());
  const auto& b = dict_get(root, "b").as_tuple();
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(b[0].as_string(), "h\xc3\xa9llo");
  EXPECT_EQ(b[1].as_string(), "\xe2\x82\xac\xf0\x9d\x84\x9e");
  const auto& c = dict_get(root, "c").as_dict();
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c[0].first.as_int(), 1);
  EXPECT_EQ(c[0].second.as_string(), "one");
  EXPECT_EQ(c[1].first.as_tuple()[0].as_int(), 2);
  EXPECT_EQ(c[1].first.as_tuple()[1].as_string(), "x");
  EXPECT_EQ(c[1].second.as_string(), "pair");
  // Keys keep insertion order.
  EXPECT_EQ(root.as_dict()[0].first.as_string(), "a");
  EXPECT_EQ(root.as_dict()[2].first.as_string(), "c");
}

TEST(Pickle, Protocol5FrameMemoizeStackGlobal) {
  UnpickleOptions opt;
  opt.globals["collections.OrderedDict"] = [](const PickleValue&, const PickleValue& args, const PickleValue&) {
    EXPECT_TRUE(args.as_tuple().empty());
    return PickleValue::dict();
  };
  const PickleValue root = load(kProtocol5, opt);
  const PickleValue p = dict_get(root, "p"), q = dict_get(root, "q");
  EXPECT_TRUE(p.same_object(q)) << "the memo must share one list";
  ASSERT_EQ(p.as_list().size(), 1u);
  EXPECT_EQ(p.as_list()[0].as_int(), 7);
  const PickleValue od = dict_get(root, "od");
  ASSERT_EQ(od.as_dict().size(), 2u);
  EXPECT_EQ(dict_get(od, "x").as_int(), 1);
  const auto& y = dict_get(od, "y").as_list();
  ASSERT_EQ(y.size(), 2u);
  EXPECT_EQ(y[0].as_float(), 1.5);
  EXPECT_EQ(y[1].as_string(), "z");
  EXPECT_EQ(dict_get(root, "b").as_bytes(), bytes("\x00\x01\xff"));
  // Without the whitelist entry the same file is refused.
  expect_error(kProtocol5, "collections.OrderedDict");
}

TEST(Pickle, ObjectsThroughNewobjAndBuild) {
  UnpickleOptions opt;
  opt.globals["__main__.P"] = object_handler();
  for (const std::string& data : {kObject2, kObject4}) {
    const PickleValue o = load(data, opt);
    ASSERT_TRUE(o.is(K::Object));
    EXPECT_EQ(o.qualified_name(), "__main__.P");
    EXPECT_TRUE(o.object_args().empty());
    EXPECT_EQ(dict_get(o.state(), "x").as_int(), 1);
  }
  expect_error(kObject2, "__main__.P");
}

TEST(Pickle, HandBuiltOpcodes) {
  // Protocol-0/1 leftovers: INT, BINSTRING, SHORT_BINSTRING, POP, POP_MARK, DUP, DICT, LIST, TUPLE.
  EXPECT_EQ(load("I42\n.").as_int(), 42);
  EXPECT_EQ(load("I-9223372036854775808\n.").as_int(), std::numeric_limits<int64_t>::min());
  EXPECT_TRUE(load("I01\n.").as_bool());
  EXPECT_FALSE(load("I00\n.").as_bool());
  EXPECT_EQ(load(bytes("T\x03\x00\x00\x00" "abc.")).as_string(), "abc");
  EXPECT_EQ(load(bytes("U\x02hi.")).as_string(), "hi");
  EXPECT_EQ(load(bytes("\x80\x04\x8d\x02\x00\x00\x00\x00\x00\x00\x00" "ok.")).as_string(), "ok");  // BINUNICODE8
  EXPECT_EQ(load(bytes("\x80\x04\x8e\x01\x00\x00\x00\x00\x00\x00\x00\x00.")).as_bytes(), bytes("\x00"));  // BINBYTES8
  EXPECT_EQ(load(bytes("B\x02\x00\x00\x00zz.")).as_bytes(), "zz");                                       // BINBYTES
  EXPECT_EQ(load(bytes("K\x01K\x02" "0.")).as_int(), 1);                        // POP
  EXPECT_EQ(load(bytes("K\x05(K\x01K\x02" "1.")).as_int(), 5);                  // POP_MARK
  EXPECT_EQ(load(bytes("K\x03" "2\x86.")).as_tuple()[1].as_int(), 3);           // DUP + TUPLE2
  const PickleValue d = load(bytes("(U\x01kK\x09" "d."));                       // DICT
  EXPECT_EQ(dict_get(d, "k").as_int(), 9);
  const PickleValue l = load(bytes("(K\x01K\x02l."));                           // LIST
  EXPECT_EQ(l.as_list().size(), 2u);
  const PickleValue t = load(bytes("(K\x01K\x02K\x03t."));                      // TUPLE
  EXPECT_EQ(t.as_tuple()[2].as_int(), 3);
  EXPECT_EQ(load(bytes("\x80\x02\x8a\x00.")).as_int(), 0);                      // LONG1 of zero bytes
  EXPECT_EQ(load(bytes("\x80\x02\x8a\x01\xff.")).as_int(), -1);
  EXPECT_EQ(load(bytes("\x80\x02\x8b\x02\x00\x00\x00\x00\x80.")).as_int(), -32768);  // LONG4
  EXPECT_EQ(load(bytes("\x80\x02\x8a\x09\xff\xff\xff\xff\xff\xff\xff\xff\xff.")).as_int(), -1);  // 9-byte -1
  EXPECT_EQ(load(bytes("\x80\x02}(K\x01U\x01" "aK\x01U\x01" "bu.")).as_dict().size(), 1u) << "repeated key replaces";
  EXPECT_EQ(load(bytes("\x80\x02}(K\x01U\x01" "aK\x01U\x01" "bu.")).as_dict()[0].second.as_string(), "b");
  // LONG_BINPUT / LONG_BINGET
  const PickleValue shared = load(bytes("\x80\x02]r\x05\x00\x00\x00j\x05\x00\x00\x00\x86."));
  EXPECT_TRUE(shared.as_tuple()[0].same_object(shared.as_tuple()[1]));
}

TEST(Pickle, LargeDictUsesHashIndexAndKeepsOrder) {
  std::string data = "\x80\x02}(";
  for (int i = 0; i < 300; ++i) {
    data += "M";
    data += static_cast<char>(i & 0xff);
    data += static_cast<char>(i >> 8);
    data += "K";
    data += static_cast<char>(i % 7);
  }
  data += "M";
  data += static_cast<char>(5);
  data += static_cast<char>(0);
  data += "N";  // {5: None} replaces the value of key 5
  data += "u.";
  const PickleValue d = load(data);
  ASSERT_EQ(d.as_dict().size(), 300u);
  EXPECT_EQ(d.as_dict()[299].first.as_int(), 299);
  EXPECT_TRUE(d.as_dict()[5].second.is_none());
}

TEST(Pickle, RejectsNonWhitelistedGlobalsWithoutRunningThem) {
  test::ScratchDir dir;
  const std::string marker = (dir / "PWNED").string();
  // GLOBAL 'os system' + REDUCE('touch <marker>').
  std::string cmd = "touch " + marker;
  std::string evil = bytes("\x80\x02" "cos\nsystem\nq\x00X");
  const auto n = static_cast<std::uint32_t>(cmd.size());
  evil += std::string(reinterpret_cast<const char*>(&n), 4) + cmd + "\x85R.";
  expect_error(evil, "os.system");
  expect_error(evil, "not allowed");
  // What CPython actually writes for os.system on Linux: GLOBAL 'posix system'.
  expect_error(bytes("\x80\x02" "cposix\x0asystem\x0aq\x00X\x0b\x00\x00\x00touch PWNEDq\x01\x85q\x02Rq\x03."), "posix.system");
  // STACK_GLOBAL spelling.
  expect_error(bytes("\x80\x04\x8c\x08" "builtins\x8c\x04" "eval\x93)R."), "builtins.eval");
  EXPECT_FALSE(std::filesystem::exists(marker));
  EXPECT_FALSE(std::filesystem::exists("PWNED"));
  // Whitelisted for reference only (empty handler): may be pushed, not called.
  UnpickleOptions opt;
  opt.globals["torch.FloatStorage"] = nullptr;
  EXPECT_EQ(load("ctorch\nFloatStorage\n.", opt).qualified_name(), "torch.FloatStorage");
  expect_error(bytes("ctorch\nFloatStorage\n)R."), "not called", opt);
}

TEST(Pickle, MalformedPrograms) {
  expect_error(bytes("\x80\x02\xff."), "opcode 0xff");
  expect_error(bytes("\x80\x02\xff."), "offset 2");
  expect_error(bytes("\x80\x02" "0."), "underflow");       // POP on an empty stack
  expect_error(bytes("\x80\x02."), "underflow");           // STOP on an empty stack
  expect_error(bytes("\x80\x02K\x01(a."), "underflow");    // APPEND cannot reach below a MARK
  expect_error(bytes("\x80\x02K\x01\x87."), "underflow");  // TUPLE3 with one value
  expect_error(bytes("\x80\x02K\x01t."), "MARK");          // TUPLE without MARK
  expect_error(bytes("\x80\x02h\x05."), "memo");           // BINGET of an undefined index
  expect_error(bytes("\x80\x02K\x01"), "STOP");            // no STOP
  expect_error(bytes("\x80\x06N."), "protocol");
  expect_error(bytes("\x80\x02X\x02\x00\x00\x00\xc3(."), "UTF-8");
  expect_error(bytes("\x80\x02\x8a\x09\x00\x00\x00\x00\x00\x00\x00\x00\x01."), "int64");  // 2**64
  expect_error(bytes("\x80\x02\x8a\x09\xff\xff\xff\xff\xff\xff\xff\x7f\xff."), "int64");  // -2**63-1
  expect_error(bytes("\x80\x02}]N" "s."), "unhashable");                                  // {[]: None}
  expect_error(bytes("\x80\x02K\x01K\x02" "a."), "APPEND needs a list");
  expect_error(bytes("\x80\x02(K\x01" "d."), "odd");
  expect_error(bytes("\x80\x02(N\x85Q."), "persistent");  // BINPERSID without a loader
  expect_error("I12x\n.", "INT");
}

TEST(Pickle, TruncationAtEveryOffsetIsAnError) {
  for (const std::string* data : {&kProtocol2, &kProtocol5}) {
    UnpickleOptions opt;
    opt.globals["collections.OrderedDict"] = [](const PickleValue&, const PickleValue&, const PickleValue&) {
      return PickleValue::dict();
    };
    ASSERT_NO_THROW(load(*data, opt));
    for (std::size_t k = 0; k < data->size(); ++k) {
      EXPECT_THROW(load(data->substr(0, k), opt), trig::Error) << "prefix of " << k << " bytes";
    }
  }
  expect_error(bytes("\x80\x02X\xff\x00\x00\x00" "abc."), "truncated");
  expect_error(bytes("\x80\x02\x95\xff\x00\x00\x00\x00\x00\x00\x00N."), "truncated");
  expect_error(bytes("\x80\x02" "cos\nsys"), "truncated");
}

TEST(Pickle, EveryByteFlipIsAnErrorOrAValue) {
  UnpickleOptions opt;
  opt.globals["collections.OrderedDict"] = [](const PickleValue&, const PickleValue&, const PickleValue&) {
    return PickleValue::dict();
  };
  std::size_t errors = 0;
  for (const std::string* data : {&kProtocol2, &kProtocol5}) {
    for (std::size_t i = 0; i < data->size(); ++i) {
      for (int mask : {0x01, 0x80, 0xff}) {
        std::string bad = *data;
        bad[i] = static_cast<char>(bad[i] ^ mask);
        try {
          load(bad, opt);
        } catch (const trig::Error&) {
          ++errors;
        } catch (...) {
          ADD_FAILURE() << "non-trig::Error exception at byte " << i;
        }
      }
    }
  }
  EXPECT_GT(errors, 100u);
}

TEST(Pickle, HostileStructuresHitLimits) {
  // 1000 nested TUPLE1s exceed the default depth limit of 256.
  std::string deep = "\x80\x02)" + std::string(1000, '\x85') + ".";
  expect_error(deep, "nesting");
  // A list appended to itself (CPython: l = []; l.append(l)) is refused, not turned into a cycle.
  expect_error(bytes("\x80\x02]q\x00h\x00" "a."), "recursive");
  // A list inside a tuple may not be modified afterwards (that is the only way to build a cycle).
  expect_error(bytes("\x80\x02]q\x00\x85q\x01h\x00h\x01" "a."), "recursive");
  UnpickleOptions small;
  small.limits.max_container_items = 4;
  expect_error(bytes("\x80\x02(K\x01K\x02K\x03K\x04K\x05l."), "limit", small);
  small.limits.max_memo = 2;
  expect_error(bytes("\x80\x02K\x01q\x00q\x01q\x02."), "memo", small);
}

TEST(Pickle, PersistentIdsAndHandlerErrorsCarryTheFile) {
  UnpickleOptions opt;
  opt.persistent_load = [](const PickleValue& pid) {
    if (pid.as_tuple()[0].as_string() != "ok") TRIG_FAIL("", "", "unknown persistent id");
    return PickleValue::integer(99);
  };
  EXPECT_EQ(load(bytes("\x80\x02U\x02ok\x85Q."), opt).as_int(), 99);
  expect_error(bytes("\x80\x02U\x02no\x85Q."), "unknown persistent id", opt);
  opt.globals["m.f"] = [](const PickleValue&, const PickleValue& args, const PickleValue&) {
    return PickleValue::integer(args.as_tuple().at(0).as_int() * 2);  // wrong kinds throw trig::Error
  };
  EXPECT_EQ(load(bytes("cm\nf\nK\x15\x85R."), opt).as_int(), 42);
  expect_error(bytes("cm\nf\nN\x85R."), "expected int", opt);
}

TEST(Pickle, ReprIsBounded) {
  const PickleValue root = load(kProtocol2);
  const std::string r = root.repr(40);
  EXPECT_LE(r.size(), 44u);
  EXPECT_EQ(r.substr(0, 6), "{'a': ");
}

}  // namespace
}  // namespace trig::io
