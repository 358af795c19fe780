#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"

namespace trig {
namespace {

struct HeadOptions {
  int64_t features = 256;
  std::vector<int64_t> layers{4, 11, 17, 23};
  template <class V>
  void visit(V&& v) {
    v("features", features);
    v("layers", layers);
  }
  void check() const { TRIG_CHECK(features > 0, "", "features", "must be > 0, got ", features); }
};

struct DatasetEntry {
  std::string type = "prepared";
  double weight = 1.0;
  template <class V>
  void visit(V&& v) {
    v("type", type);
    v("weight", weight);
  }
};

struct RootOptions {
  std::string name = "trig";
  int64_t embed_dim = 1024;
  double lr = 1e-4;
  float dropout = 0.25f;
  bool frozen = true;
  std::optional<int64_t> seed;
  HeadOptions head;
  std::vector<DatasetEntry> datasets;
  std::map<std::string, double> loss_weights;
  template <class V>
  void visit(V&& v) {
    v("name", name);
    v("embed_dim", embed_dim);
    v("lr", lr);
    v("dropout", dropout);
    v("frozen", frozen);
    v("seed", seed);
    v("head", head);
    v("datasets", datasets);
    v("loss_weights", loss_weights);
  }
};

void write(const std::filesystem::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "<no error>";
}


}  // namespace

TEST(Config, DefaultsWhenEmpty) {
  const auto opts = read_options<RootOptions>(Config::from_string(""));
  EXPECT_EQ(opts.embed_dim, 1024);
  EXPECT_EQ(opts.head.layers, (std::vector<int64_t>{4, 11, 17, 23}));
  EXPECT_FALSE(opts.seed.has_value());
}

TEST(Config, ReadsTypedValuesAndNestedStructs) {
  const auto cfg = Config::from_string(R"(
name: tiny
embed_dim: 64
lr: 3.0e-4
frozen: false
seed: 7
head: {features: 32, layers: [0, 1]}
datasets:
  - {type: nuscenes, weight: 6}
  - {type: waymo}
loss_weights: {depth: 1.0, traj: 0.5}
)");
  const auto o = read_options<RootOptions>(cfg);
  EXPECT_EQ(o.name, "tiny");
  EXPECT_EQ(o.embed_dim, 64);
  EXPECT_DOUBLE_EQ(o.lr, 3e-4);
  EXPECT_FALSE(o.frozen);
  EXPECT_EQ(o.seed.value(), 7);
  EXPECT_EQ(o.head.features, 32);
  EXPECT_EQ(o.head.layers, (std::vector<int64_t>{0, 1}));
  ASSERT_EQ(o.datasets.size(), 2u);
  EXPECT_EQ(o.datasets[0].type, "nuscenes");
  EXPECT_DOUBLE_EQ(o.datasets[0].weight, 6.0);
  EXPECT_DOUBLE_EQ(o.datasets[1].weight, 1.0);
  EXPECT_DOUBLE_EQ(o.loss_weights.at("traj"), 0.5);
  const auto head = read_options<HeadOptions>(cfg, "head");
  EXPECT_EQ(head.features, 32);
  EXPECT_EQ(read_options<HeadOptions>(cfg, "absent").features, 256);
}

TEST(Config, InheritanceLaterOverridesEarlier) {
  test::ScratchDir dir;
  std::filesystem::create_directories(dir / "base");
  write(dir / "base" / "a.yaml", "name: a\nembed_dim: 128\nhead: {features: 16, layers: [1, 2, 3]}\n");
  write(dir / "base" / "b.yaml", "_base_: a.yaml\nembed_dim: 256\nlr: 0.5\n");
  write(dir / "c.yaml", "lr: 0.1\nhead: {features: 8}\n");
  write(dir / "top.yaml", "_base_: [base/b.yaml, c.yaml]\nname: top\n");
  const auto cfg = Config::load((dir / "top.yaml").string());
  const auto o = read_options<RootOptions>(cfg);
  EXPECT_EQ(o.name, "top");        // the file over its bases
  EXPECT_EQ(o.embed_dim, 256);     // b over its base a
  EXPECT_DOUBLE_EQ(o.lr, 0.1);     // c (later) over b (earlier)
  EXPECT_EQ(o.head.features, 8);   // maps merge key by key
  EXPECT_EQ(o.head.layers, (std::vector<int64_t>{1, 2, 3}));
  EXPECT_EQ(cfg.origin("head.features"), (dir / "c.yaml").string());
  EXPECT_EQ(cfg.origin("head.layers"), (dir / "base" / "b.yaml").parent_path().string() + "/a.yaml");
  EXPECT_FALSE(cfg.has("_base_"));
}

TEST(Config, InheritanceErrors) {
  test::ScratchDir dir;
  write(dir / "x.yaml", "_base_: y.yaml\n");
  write(dir / "y.yaml", "_base_: x.yaml\n");
  EXPECT_NE(error_of([&] { Config::load((dir / "x.yaml").string()); }).find("cycle"), std::string::npos);
  write(dir / "m.yaml", "_base_: missing.yaml\n");
  const auto e = error_of([&] { Config::load((dir / "m.yaml").string()); });
  EXPECT_NE(e.find("m.yaml"), std::string::npos) << e;
  EXPECT_NE(e.find("missing.yaml"), std::string::npos) << e;
  EXPECT_NE(error_of([&] { Config::load((dir / "nope.yaml").string()); }).find("not found"), std::string::npos);
  write(dir / "bad.yaml", "a: [1, 2\n");
  const auto syntax = error_of([&] { Config::load((dir / "bad.yaml").string()); });
  EXPECT_NE(syntax.find("bad.yaml"), std::string::npos) << syntax;
  EXPECT_NE(syntax.find("line"), std::string::npos) << syntax;
  write(dir / "list.yaml", "- 1\n- 2\n");
  EXPECT_NE(error_of([&] { Config::load((dir / "list.yaml").string()); }).find("map"), std::string::npos);
}

TEST(Config, CommandLineOverrides) {
  auto cfg = Config::from_string("lr: 0.1\nhead: {features: 8}\n");
  cfg.set("head.features=64");
  cfg.set("head.layers=[3, 5]");
  cfg.set("seed=11");
  cfg.set("name=with=equals");
  const auto o = read_options<RootOptions>(cfg);
  EXPECT_EQ(o.head.features, 64);
  EXPECT_EQ(o.head.layers, (std::vector<int64_t>{3, 5}));
  EXPECT_EQ(o.seed.value(), 11);
  EXPECT_EQ(o.name, "with=equals");
  EXPECT_EQ(cfg.origin("head.features"), "--set head.features");
  EXPECT_THROW(cfg.set("no_equals"), Error);
  EXPECT_THROW(cfg.set("=3"), Error);
  EXPECT_THROW(cfg.set("a..b=3"), Error);
  EXPECT_NE(error_of([&] { cfg.set("lr.x=3"); }).find("not a map"), std::string::npos);
}

TEST(Config, UnknownKeyNamesFileKeyAndSuggestion) {
  test::ScratchDir dir;
  write(dir / "base.yaml", "head: {featurs: 8}\n");
  write(dir / "top.yaml", "_base_: base.yaml\nembed_dim: 3\n");
  const auto cfg = Config::load((dir / "top.yaml").string());
  const auto e = error_of([&] { read_options<RootOptions>(cfg); });
  EXPECT_NE(e.find("base.yaml"), std::string::npos) << e;          // the file that wrote the key
  EXPECT_NE(e.find("head.featurs"), std::string::npos) << e;       // the key
  EXPECT_NE(e.find("did you mean 'head.features'"), std::string::npos) << e;
  auto top = Config::from_string("embedim: 3\n", "top.yaml");
  const auto e2 = error_of([&] { read_options<RootOptions>(top); });
  EXPECT_NE(e2.find("did you mean 'embed_dim'"), std::string::npos) << e2;
  auto over = Config::from_string("");
  over.set("head.layer=[1]");
  const auto e3 = error_of([&] { read_options<RootOptions>(over); });
  EXPECT_NE(e3.find("--set head.layer"), std::string::npos) << e3;
  auto in_list = Config::from_string("datasets: [{type: kitti, wieght: 2}]\n", "mix.yaml");
  const auto e4 = error_of([&] { read_options<RootOptions>(in_list); });
  EXPECT_NE(e4.find("datasets[0].wieght"), std::string::npos) << e4;
  EXPECT_NE(e4.find("mix.yaml"), std::string::npos) << e4;
}

TEST(Config, MistypedValuesAreErrors) {
  const auto check = [](const std::string& yaml, const std::string& key, const std::string& expected) {
    const auto cfg = Config::from_string(yaml, "t.yaml");
    const auto e = error_of([&] { read_options<RootOptions>(cfg); });
    EXPECT_NE(e.find("t.yaml"), std::string::npos) << e;
    EXPECT_NE(e.find(key), std::string::npos) << e;
    EXPECT_NE(e.find(expected), std::string::npos) << e;
  };
  check("embed_dim: 1.5\n", "embed_dim", "an integer");
  check("embed_dim: big\n", "embed_dim", "an integer");
  check("lr: fast\n", "lr", "a number");
  check("frozen: maybe\n", "frozen", "true or false");
  check("head: 3\n", "head", "a map");
  check("head: {layers: 4}\n", "head.layers", "a list");
  check("head: {layers: [1, x]}\n", "head.layers[1]", "an integer");
  check("name: [a]\n", "name", "a string");
  check("head: {features: -1}\n", "head.features", "must be > 0");
}

TEST(Config, ResolvedConfigRoundTrips) {
  test::ScratchDir dir;
  write(dir / "a.yaml", "lr: 0.0001\ndropout: 0.1\nhead: {layers: [4, 11]}\n");
  write(dir / "b.yaml", "_base_: a.yaml\nname: b\ndatasets: [{type: ddad, weight: 0.3}]\n");
  auto cfg = Config::load((dir / "b.yaml").string(), {"embed_dim=96"});
  const std::string text = cfg.to_yaml();
  const auto again = Config::from_string(text);
  EXPECT_EQ(again.to_yaml(), text);
  const auto o1 = read_options<RootOptions>(cfg);
  // Typed write -> read gives the same values, bit for bit.
  const auto written = yaml_to_string(write_options(o1));
  const auto o2 = read_options<RootOptions>(Config::from_string(written));
  EXPECT_EQ(yaml_to_string(write_options(o2)), written);
  EXPECT_EQ(o2.lr, o1.lr);
  EXPECT_EQ(o2.dropout, o1.dropout);
  EXPECT_EQ(o2.embed_dim, 96);
  EXPECT_EQ(o2.datasets[0].weight, 0.3);
  cfg.save((dir / "resolved.yaml").string());
  EXPECT_EQ(Config::load((dir / "resolved.yaml").string()).to_yaml(), text);
}

TEST(Config, NearestKey) {
  EXPECT_EQ(edit_distance("kitten", "sitting"), 3u);
  EXPECT_EQ(edit_distance("", "abc"), 3u);
  EXPECT_EQ(nearest_key("lerning_rate", {"lr", "learning_rate", "warmup"}), "learning_rate");
  EXPECT_THROW(check_choice("vgt", {"trig", "vggt"}, "schedule"), Error);
  EXPECT_NO_THROW(check_choice("vggt", {"trig", "vggt"}, "schedule"));
}

}  // namespace trig

namespace trig {
// A YAML key that is not a plain name ("? [a, b]: 1", or a map as the key) is a trig::Error naming the
// file, not yaml-cpp's own exception (found by fuzz_rig_yaml).
TEST(Config, AliasExpansionAndNestingAreBounded) {
  // Seven levels of ten aliases each: 10^7 paths through 70 nodes ("billion laughs").
  std::string yaml = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n";
  for (int level = 1; level < 7; ++level) {
    const std::string prev = "*a" + std::to_string(level - 1);
    yaml += "a" + std::to_string(level) + ": &a" + std::to_string(level) + " [";
    for (int k = 0; k < 10; ++k) yaml += (k ? ", " : "") + prev;
    yaml += "]\n";
  }
  try {
    (void)Config::from_string(yaml, "bomb.yaml");
    ADD_FAILURE() << "an alias bomb was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bomb.yaml: more than 1048576 nodes counted along paths"), std::string::npos) << e.what();
  }
  const std::string deep = "k: " + std::string(100, '[') + std::string(100, ']') + "\n";
  try {
    (void)Config::from_string(deep, "deep.yaml");
    ADD_FAILURE() << "100 nested lists were accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("deep.yaml: nested deeper than 64 levels"), std::string::npos) << e.what();
  }
  // Ordinary anchors still work.
  const auto ok = Config::from_string("base: &b {lr: 0.5}\ntrain: *b\n", "ok.yaml");
  EXPECT_EQ(ok.at("train.lr").as<double>(), 0.5);
}

TEST(Config, NonScalarKeysAreAnError) {
  for (const char* text : {"? [a, b]\n: 1\n", "model:\n  ? {x: 1}\n  : 2\n"}) {
    try {
      Config::from_string(text, "keys.yaml");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("keys must be plain names"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("keys.yaml"), std::string::npos) << e.what();
    }
  }
}

// yaml-cpp writes every key as an implicit key, which YAML limits to 1024 characters: a longer one made
// to_yaml() (saved in every checkpoint) unreadable. Keys are names of at most 256 bytes, no control
// characters, wherever the map is (maps in lists are copied whole by merge, so they are checked apart).
TEST(Config, KeysAreShortNamesAndAlwaysReadBack) {
  const auto expect_error = [](const std::string& text, const std::string& what) {
    try {
      Config::from_string(text, "keys.yaml");
      ADD_FAILURE() << "accepted: " << text.substr(0, 80);
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("keys.yaml"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  const std::string long_key(257, 'k');
  expect_error(long_key + ": 1\n", "a key of 257 bytes");
  expect_error("data:\n  datasets:\n    - {type: kitti, " + long_key + ": 1}\n", "data.datasets[0]");
  expect_error("model:\n  \"de\\x01pth\": 1\n", "control character (byte 0x01 at offset 2)");
  expect_error("model:\n  \"a\\tb\": 1\n", "control character (byte 0x09 at offset 1)");
  // Invalid UTF-8 would be written back as U+FFFD, 3 bytes a byte: the key would change and grow.
  expect_error("model:\n  k\xffk: 1\n", "not valid UTF-8: a byte that cannot start a sequence (byte 0xff at offset 1)");
  expect_error("model:\n  k\xe2\x82: 1\n", "not valid UTF-8: a truncated sequence");
  expect_error("model:\n  k\xed\xa0\x80: 1\n", "not valid UTF-8: a surrogate");  // U+D800
  expect_error("model:\n  k\xc0\xafk: 1\n", "overlong form");  // '/'
  expect_error("model:\n  k\xef\xbf\xbe: 1\n", "noncharacter");  // U+FFFE

  // The longest key, made of characters the emitter escapes or quotes, writes and reads back.
  std::string key;
  while (key.size() + 2 <= 256) key += "\xc2\x85";  // U+0085 (NEL), escaped as \N
  const Config config = Config::from_string("model:\n  \"" + key + "\": [1, 2]\n  \"#: '\\\"\": x\n", "keys.yaml");
  const std::string text = config.to_yaml();
  EXPECT_GT(text.size(), 256u);
  const Config again = Config::from_string(text, "<to_yaml>");
  EXPECT_EQ(again.to_yaml(), text);
  EXPECT_TRUE(again.has("model." + key));

  try {
    Config c;
    c.set(long_key + "=1");
    ADD_FAILURE() << "--set accepted a 257-byte key";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("at most 256 bytes"), std::string::npos) << e.what();
  }
}
// Every config shipped in configs/ loads (bases included) under the key rules above, and what
// trig_train saves of it into a checkpoint reads back to the same text.
TEST(Config, EveryShippedConfigLoadsAndReadsBack) {
  int count = 0;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(test::source_dir() / "configs")) {
    if (entry.path().extension() != ".yaml") continue;
    SCOPED_TRACE(entry.path().string());
    const Config config = Config::load(entry.path().string());
    const std::string text = config.to_yaml();
    EXPECT_EQ(Config::from_string(text, "<to_yaml>").to_yaml(), text);
    ++count;
  }
  EXPECT_GE(count, 25) << "configs/ not found or emptied";
}
}  // namespace trig
