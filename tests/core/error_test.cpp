#include <gtest/gtest.h>

#include "trig/core/error.h"
#include "trig/core/log.h"

namespace trig {

TEST(Error, CarriesFileFieldAndReason) {
  try {
    TRIG_CHECK(1 + 1 == 3, "scene.json", "cameras[2].K", "expected 3x3, got ", 2, "x3");
    FAIL() << "TRIG_CHECK did not throw";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), "scene.json");
    EXPECT_EQ(e.field(), "cameras[2].K");
    EXPECT_EQ(e.reason(), "expected 3x3, got 2x3");
    EXPECT_STREQ(e.what(), "scene.json: cameras[2].K: expected 3x3, got 2x3");
  }
}

TEST(Error, LongFieldsAndReasonsKeepTheirHeadAndTail) {
  // A message quoting a hostile file (a 1 MB CSV cell) stays one readable line.
  const std::string cell = "head" + std::string(1 << 20, 'x') + "tail";
  const Error e("m.csv", "row 2." + cell, "cell '" + cell + "' is not a number");
  const std::string what = e.what();
  EXPECT_LT(what.size(), 1500u);
  EXPECT_EQ(what.rfind("m.csv: row 2.head", 0), 0u) << what.substr(0, 80);
  EXPECT_NE(what.find("characters left out"), std::string::npos);
  EXPECT_NE(what.find("is not a number"), std::string::npos);
  EXPECT_LE(e.field().size(), 300u);
  const Error short_one("f", "k", std::string(1024, 'y'));
  EXPECT_EQ(short_one.reason(), std::string(1024, 'y'));  // at the limit: unchanged
}

TEST(Error, OmitsEmptyParts) {
  EXPECT_STREQ(Error("", "", "bad").what(), "bad");
  EXPECT_STREQ(Error("a.yaml", "", "bad").what(), "a.yaml: bad");
  EXPECT_STREQ(Error("", "lr", "bad").what(), "lr: bad");
  EXPECT_NO_THROW(TRIG_CHECK(true, "f", "k", "never"));
}

TEST(Logging, LevelsParseAndUnknownIsAnError) {
  EXPECT_EQ(parse_log_level("debug"), spdlog::level::debug);
  EXPECT_EQ(parse_log_level("warn"), spdlog::level::warn);
  EXPECT_THROW(parse_log_level("verbose", "--log-level"), Error);
  try {
    parse_log_level("verbose", "--log-level");
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--log-level"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("verbose"), std::string::npos);
  }
}

TEST(Logging, WritesToTheLogFile) {
  const std::string path = ::testing::TempDir() + "/trig_log_test.log";
  std::remove(path.c_str());
  init_logging({"info", path});
  spdlog::info("hello {}", 42);
  spdlog::debug("hidden");
  spdlog::default_logger()->flush();
  FILE* f = std::fopen(path.c_str(), "r");
  ASSERT_NE(f, nullptr);
  char buf[512] = {0};
  const size_t n = std::fread(buf, 1, sizeof(buf) - 1, f);
  std::fclose(f);
  const std::string text(buf, n);
  EXPECT_NE(text.find("hello 42"), std::string::npos);
  EXPECT_EQ(text.find("hidden"), std::string::npos);
  init_logging({"warn", ""});
  EXPECT_THROW(init_logging({"info", path + "/under-a-file.log"}), Error);  // parent is a file
}

}  // namespace trig
