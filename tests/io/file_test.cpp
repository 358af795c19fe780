// Limits of the generic readers: files read whole, JSON nesting, declared image sizes.
#include <gtest/gtest.h>

#include <filesystem>
#include <limits>
#include <string>

#include "tests/support/shared_data.h"
#include "trig/io/file.h"
#include "trig/io/image.h"
#include "trig/io/json.h"

namespace trig::io {
namespace {

using test::expect_error;
using test::ScratchDir;
using test::write_bytes;

TEST(FileLimits, FilesReadWholeAreCappedBeforeAllocating) {
  ScratchDir dir;
  const auto big = dir / "big.json";
  write_bytes(big, "{}");
  std::filesystem::resize_file(big, kMaxReadFileBytes + 1);  // sparse: nothing is written
  expect_error([&] { (void)read_file(big); }, big.string(), "files read whole are limited to 1024 MiB");
  std::filesystem::resize_file(big, 2);
  EXPECT_EQ(read_file(big), "{}");
}

TEST(FileLimits, JsonNestingIsBounded) {
  const auto nested = [](int levels) { return std::string(levels, '[') + std::string(levels, ']'); };
  EXPECT_TRUE(parse_json(nested(kMaxJsonDepth), "ok.json").is_array());
  expect_error([&] { (void)parse_json(nested(kMaxJsonDepth + 1), "deep.json"); }, "deep.json",
               "JSON nested deeper than 64 levels");
  // A million levels: refused at level 65, long before anything recursive could run.
  expect_error([&] { (void)parse_json(nested(1000000), "bomb.json"); }, "bomb.json", "nested deeper");
  expect_error([&] { (void)parse_json("{\"a\": [1, 2", "cut.json"); }, "cut.json", "not valid JSON");
  EXPECT_EQ(parse_json(R"({"a": {"b": [1, 2]}})", "f.json")["a"]["b"][1], 2);
}

TEST(FileLimits, JsonIntegersAreWholeAndWithinInt64) {
  const auto v = parse_json(R"({"ok": -9223372036854775808, "max": 9223372036854775807, "over": 9223372036854775808,
                               "float": 8.0, "big": 1e20, "text": "8"})",
                            "s.json");
  EXPECT_EQ(json_integer(v["ok"], "s.json", "ok"), std::numeric_limits<int64_t>::min());
  EXPECT_EQ(json_integer(v["max"], "s.json", "max"), std::numeric_limits<int64_t>::max());
  expect_error([&] { (void)json_integer(v["over"], "s.json", "over"); }, "s.json", "over: integer 9223372036854775808 is out of range");
  expect_error([&] { (void)json_integer(v["float"], "s.json", "float"); }, "s.json", "float: expected an integer, got a float");
  expect_error([&] { (void)json_integer(v["big"], "s.json", "big"); }, "s.json", "expected an integer, got a float");
  expect_error([&] { (void)json_integer(v["text"], "s.json", "text"); }, "s.json", "expected an integer, got a string");
}

TEST(FileLimits, DeclaredImageSizesAreBounded) {
  check_image_size(1920, 1080, "f", "w");
  check_image_size(kMaxImagePixels, 1, "f", "w");
  expect_error([] { check_image_size(0, 10, "cam.json", "cameras[0]"); }, "cam.json", "cameras[0]: image size must be positive, got 0x10");
  expect_error([] { check_image_size(100000, 100000, "cam.json", "cameras[1]"); }, "cam.json",
               "cameras[1]: image size 100000x100000 is more than the 33554432 pixels accepted");
  // Sides near int64's range: compared one by one, no wrapped product.
  expect_error([] { check_image_size(int64_t{1} << 40, int64_t{1} << 40, "c", "s"); }, "c", "is more than");
  expect_error([] { check_image_size(kMaxImagePixels + 1, 1, "c", "s"); }, "c", "is more than");
}

}  // namespace
}  // namespace trig::io
