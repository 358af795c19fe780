// Scalar logs: CRC-32C vectors, the TensorBoard event file read back by a decoder written here from
// the format (TFRecord framing + protobuf wire format, bitwise CRC), CsvLog round trip and resume,
// strict CSV reading, and the PNG plots.

#include "trig/train/scalar_log.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "tests/support/shared_data.h"
#include "trig/core/error.h"
#include "trig/io/plot.h"

namespace trig::train {
namespace {

using test::ScratchDir;

// ---- an independent reader -------------------------------------------------------------------------

// Bit by bit, no table: a second implementation to check the library's against.
uint32_t crc32c_bitwise(const std::string& bytes) {
  uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : bytes) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0x82F63B78u & (0u - (c & 1u)));
  }
  return ~c;
}

uint32_t masked(uint32_t c) { return ((c >> 15) | (c << 17)) + 0xa282ead8u; }

uint64_t le(const std::string& s, size_t at, int bytes) {
  uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= static_cast<uint64_t>(static_cast<unsigned char>(s[at + i])) << (8 * i);
  return v;
}

// The payloads of a TFRecord file; throws std::runtime_error on truncation or a CRC mismatch.
std::vector<std::string> read_records(const std::string& file) {
  std::vector<std::string> records;
  size_t at = 0;
  while (at < file.size()) {
    if (file.size() - at < 12) throw std::runtime_error("truncated record header");
    const uint64_t length = le(file, at, 8);
    if (masked(crc32c_bitwise(file.substr(at, 8))) != le(file, at + 8, 4)) throw std::runtime_error("length crc");
    if (file.size() - at - 12 < length + 4) throw std::runtime_error("truncated record data");
    std::string data = file.substr(at + 12, length);
    if (masked(crc32c_bitwise(data)) != le(file, at + 12 + length, 4)) throw std::runtime_error("data crc");
    records.push_back(std::move(data));
    at += 12 + length + 4;
  }
  return records;
}

struct Field {
  int number = 0, wire = 0;
  uint64_t integer = 0;  // varint, fixed64 or fixed32 bits
  std::string bytes;     // length-delimited
};

uint64_t read_varint(const std::string& s, size_t& at) {
  uint64_t v = 0;
  for (int shift = 0; shift < 64; shift += 7) {
    if (at >= s.size()) throw std::runtime_error("truncated varint");
    const auto b = static_cast<unsigned char>(s[at++]);
    v |= static_cast<uint64_t>(b & 0x7F) << shift;
    if (!(b & 0x80)) return v;
  }
  throw std::runtime_error("varint too long");
}

std::vector<Field> read_message(const std::string& s) {
  std::vector<Field> fields;
  size_t at = 0;
  while (at < s.size()) {
    const uint64_t key = read_varint(s, at);
    Field f;
    f.number = static_cast<int>(key >> 3);
    f.wire = static_cast<int>(key & 7);
    if (f.wire == 0) {
      f.integer = read_varint(s, at);
    } else if (f.wire == 1 || f.wire == 5) {
      const int n = f.wire == 1 ? 8 : 4;
      if (s.size() - at < static_cast<size_t>(n)) throw std::runtime_error("truncated fixed field");
      f.integer = le(s, at, n);
      at += n;
    } else if (f.wire == 2) {
      const uint64_t n = read_varint(s, at);
      if (s.size() - at < n) throw std::runtime_error("truncated bytes field");
      f.bytes = s.substr(at, n);
      at += n;
    } else {
      throw std::runtime_error("unexpected wire type " + std::to_string(f.wire));
    }
    fields.push_back(std::move(f));
  }
  return fields;
}

struct DecodedEvent {
  double wall_time = 0;
  int64_t step = 0;
  std::string file_version;
  std::vector<std::pair<std::string, float>> values;
  int64_t session_status = -1;  // -1: no session_log
};

DecodedEvent decode_event(const std::string& payload) {
  DecodedEvent e;
  for (const auto& f : read_message(payload)) {
    if (f.number == 1 && f.wire == 1) {
      std::memcpy(&e.wall_time, &f.integer, 8);
    } else if (f.number == 2 && f.wire == 0) {
      e.step = static_cast<int64_t>(f.integer);
    } else if (f.number == 3 && f.wire == 2) {
      e.file_version = f.bytes;
    } else if (f.number == 5 && f.wire == 2) {
      for (const auto& v : read_message(f.bytes)) {
        if (v.number != 1 || v.wire != 2) throw std::runtime_error("unexpected Summary field");
        std::string tag;
        float value = std::nanf("");
        for (const auto& g : read_message(v.bytes)) {
          if (g.number == 1 && g.wire == 2) tag = g.bytes;
          else if (g.number == 2 && g.wire == 5) {
            const auto bits = static_cast<uint32_t>(g.integer);
            std::memcpy(&value, &bits, 4);
          } else throw std::runtime_error("unexpected Value field");
        }
        e.values.emplace_back(tag, value);
      }
    } else if (f.number == 7 && f.wire == 2) {
      e.session_status = 0;
      for (const auto& g : read_message(f.bytes))
        if (g.number == 1 && g.wire == 0) e.session_status = static_cast<int64_t>(g.integer);
    } else {
      throw std::runtime_error("unexpected Event field " + std::to_string(f.number));
    }
  }
  return e;
}

std::vector<std::filesystem::path> event_files(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(dir))
    if (entry.path().filename().string().rfind("events.out.tfevents.", 0) == 0) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  return files;
}

bool same_float(float a, float b) { return std::memcmp(&a, &b, sizeof(float)) == 0; }

// ---- CRC -------------------------------------------------------------------------------------------

TEST(ScalarLogCrc, KnownVectors) {
  EXPECT_EQ(crc32c("123456789", 9), 0xE3069283u);
  const std::string zeros(32, '\0');
  EXPECT_EQ(crc32c(zeros.data(), zeros.size()), 0x8A9136AAu);
  EXPECT_EQ(crc32c("", 0), 0u);
  EXPECT_EQ(crc32c_bitwise("123456789"), 0xE3069283u);
  std::string bytes;
  for (int i = 0; i < 1000; ++i) bytes.push_back(static_cast<char>((i * 131 + 7) & 0xFF));
  EXPECT_EQ(crc32c(bytes.data(), bytes.size()), crc32c_bitwise(bytes));
  EXPECT_EQ(masked_crc32c(bytes.data(), bytes.size()), masked(crc32c_bitwise(bytes)));
}

// ---- TensorBoard -----------------------------------------------------------------------------------

TEST(ScalarLogTensorBoard, EventFileReadsBack) {
  ScratchDir dir;
  const double before = unix_time_now();
  std::filesystem::path path;
  {
    TensorBoardWriter tb(dir.path() / "tb");
    path = tb.path();
    tb.add_scalars(1, {{"loss/total", 0.5}, {"lr", 1e-4}}, 1000.25);
    tb.add_scalars(2, {{"loss/total", 0.1 + 0.2}}, 1001.5);
    tb.add_scalars(3, {});  // writes nothing
    tb.add_scalars(int64_t{1} << 40, {{"big", -3.75e12}}, 1002.0);
    tb.flush();
  }
  const auto files = event_files(dir.path() / "tb");
  ASSERT_EQ(files.size(), 1u);
  EXPECT_EQ(files[0], path);
  // events.out.tfevents.<seconds>.<host (may hold dots)>.<pid>.0
  const std::string prefix = "events.out.tfevents.", suffix = "." + std::to_string(getpid()) + ".0";
  const std::string filename = path.filename().string();
  ASSERT_EQ(filename.rfind(prefix, 0), 0u) << filename;
  ASSERT_GT(filename.size(), prefix.size() + suffix.size());
  ASSERT_EQ(filename.substr(filename.size() - suffix.size()), suffix) << filename;
  const std::string seconds = filename.substr(prefix.size(), filename.find('.', prefix.size()) - prefix.size());
  ASSERT_FALSE(seconds.empty());
  ASSERT_EQ(seconds.find_first_not_of("0123456789"), std::string::npos) << filename;
  EXPECT_NEAR(std::stod(seconds), before, 5.0);
  EXPECT_GT(filename.size(), prefix.size() + seconds.size() + 1 + suffix.size()) << "no host name: " << filename;

  const auto records = read_records(test::read_bytes(path));
  ASSERT_EQ(records.size(), 4u);
  const auto version = decode_event(records[0]);
  EXPECT_EQ(version.file_version, "brain.Event:2");
  EXPECT_EQ(version.step, 0);
  EXPECT_GE(version.wall_time, before - 1);
  EXPECT_TRUE(version.values.empty());

  const auto e1 = decode_event(records[1]);
  EXPECT_EQ(e1.step, 1);
  EXPECT_EQ(e1.wall_time, 1000.25);
  EXPECT_TRUE(e1.file_version.empty());
  ASSERT_EQ(e1.values.size(), 2u);
  EXPECT_EQ(e1.values[0].first, "loss/total");
  EXPECT_TRUE(same_float(e1.values[0].second, 0.5f));
  EXPECT_EQ(e1.values[1].first, "lr");
  EXPECT_TRUE(same_float(e1.values[1].second, static_cast<float>(1e-4)));

  const auto e2 = decode_event(records[2]);
  EXPECT_EQ(e2.step, 2);
  EXPECT_EQ(e2.wall_time, 1001.5);
  ASSERT_EQ(e2.values.size(), 1u);
  EXPECT_TRUE(same_float(e2.values[0].second, static_cast<float>(0.1 + 0.2)));

  const auto e3 = decode_event(records[3]);
  EXPECT_EQ(e3.step, int64_t{1} << 40);
  ASSERT_EQ(e3.values.size(), 1u);
  EXPECT_EQ(e3.values[0].first, "big");
  EXPECT_TRUE(same_float(e3.values[0].second, static_cast<float>(-3.75e12)));
}

TEST(ScalarLogTensorBoard, TruncatedOrCorruptFileIsDetected) {
  ScratchDir dir;
  std::filesystem::path path;
  {
    TensorBoardWriter tb(dir.path());
    path = tb.path();
    tb.add_scalars(7, {{"loss", 1.25}}, 5.0);
  }
  const std::string bytes = test::read_bytes(path);
  ASSERT_EQ(read_records(bytes).size(), 2u);
  // Every cut inside the last record (its header, its data, its CRC) is caught.
  const size_t last = bytes.size() - (12 + read_records(bytes)[1].size() + 4);
  for (size_t cut = last + 1; cut < bytes.size(); ++cut)
    EXPECT_THROW(read_records(bytes.substr(0, cut)), std::runtime_error) << "cut at " << cut;
  EXPECT_EQ(read_records(bytes.substr(0, last)).size(), 1u);
  for (size_t at : {size_t{0}, size_t{9}, last + 14, bytes.size() - 1}) {
    std::string bad = bytes;
    bad[at] = static_cast<char>(bad[at] ^ 0x01);
    EXPECT_THROW(read_records(bad), std::runtime_error) << "flipped byte " << at;
  }
}

TEST(ScalarLogTensorBoard, ResumeMarkerAndDistinctFiles) {
  ScratchDir dir;
  std::filesystem::path first, second;
  {
    TensorBoardWriter a(dir.path());
    TensorBoardWriter b(dir.path(), int64_t{5});  // same second, same process: the next number
    first = a.path();
    second = b.path();
    b.add_scalars(5, {{"loss", 2.0}}, 10.0);
  }
  EXPECT_NE(first, second);
  EXPECT_EQ(event_files(dir.path()).size(), 2u);
  const auto records = read_records(test::read_bytes(second));
  ASSERT_EQ(records.size(), 3u);
  EXPECT_EQ(decode_event(records[0]).file_version, "brain.Event:2");
  const auto start = decode_event(records[1]);
  EXPECT_EQ(start.session_status, 1);  // SessionLog.START
  EXPECT_EQ(start.step, 5);
  EXPECT_EQ(decode_event(records[2]).step, 5);
}

// ---- CSV -------------------------------------------------------------------------------------------

TEST(ScalarLogCsv, RoundTrip) {
  ScratchDir dir;
  const double tricky = 0.1 + 0.2;
  {
    CsvLog log(dir.path() / "run", {"loss", "lr", "val"});
    EXPECT_EQ(log.path(), dir.path() / "run" / "metrics.csv");
    log.append(0, {{"loss", 1.5}, {"lr", 1e-4}});
    log.append(10, {{"loss", tricky}, {"val", 3.0}});
    log.append(20, {{"loss", std::nan("")}, {"lr", std::numeric_limits<double>::infinity()}});
    test::expect_error([&] { log.append(30, {{"los", 1.0}}); }, "metrics.csv", "los");
    // Every row is on disk at once (flushed), before the log is closed.
    EXPECT_EQ(test::read_bytes(log.path()), "step,loss,lr,val\n0,1.5,1e-04,\n10,0.30000000000000004,,3\n20,nan,inf,\n");
  }
  const auto cols = read_csv_columns(dir.path() / "run" / "metrics.csv");
  ASSERT_EQ(cols.size(), 4u);
  EXPECT_EQ(cols.at("step"), (std::vector<double>{0, 10, 20}));
  ASSERT_EQ(cols.at("loss").size(), 3u);
  EXPECT_EQ(cols.at("loss")[0], 1.5);
  EXPECT_EQ(cols.at("loss")[1], tricky);  // exact round trip
  EXPECT_TRUE(std::isnan(cols.at("loss")[2]));
  EXPECT_EQ(cols.at("lr")[0], 1e-4);
  EXPECT_TRUE(std::isnan(cols.at("lr")[1]));  // empty cell
  EXPECT_TRUE(std::isinf(cols.at("lr")[2]));
  EXPECT_EQ(cols.at("val")[1], 3.0);
}

TEST(ScalarLogCsv, ResumeDropsRowsFromTheResumeStep) {
  ScratchDir dir;
  {
    CsvLog log(dir.path(), {"loss"});
    for (int64_t s : {0, 10, 20, 30}) log.append(s, {{"loss", 1.0 / (s + 1)}});
  }
  // A crash in the middle of a row leaves a line without its line break.
  {
    std::FILE* f = std::fopen((dir.path() / "metrics.csv").c_str(), "ab");
    std::fputs("40,0.0", f);
    std::fclose(f);
  }
  {
    CsvLog log(dir.path(), {"loss"}, int64_t{20});
    log.append(20, {{"loss", 0.5}});
  }
  auto cols = read_csv_columns(dir.path() / "metrics.csv");
  EXPECT_EQ(cols.at("step"), (std::vector<double>{0, 10, 20}));
  EXPECT_EQ(cols.at("loss"), (std::vector<double>{1.0, 1.0 / 11, 0.5}));
  // Resuming past every row keeps them all; a fresh start replaces the file.
  { CsvLog log(dir.path(), {"loss"}, int64_t{1000}); }
  EXPECT_EQ(read_csv_columns(dir.path() / "metrics.csv").at("step").size(), 3u);
  { CsvLog log(dir.path(), {"loss"}); }
  EXPECT_EQ(test::read_bytes(dir.path() / "metrics.csv"), "step,loss\n");
  // Resuming without a file starts one.
  ScratchDir empty;
  { CsvLog log(empty.path(), {"loss"}, int64_t{7}); }
  EXPECT_EQ(test::read_bytes(empty.path() / "metrics.csv"), "step,loss\n");
}

TEST(ScalarLogCsv, ResumeWithOtherColumnsIsAnError) {
  ScratchDir dir;
  { CsvLog log(dir.path(), {"loss", "lr"}); }
  const auto file = (dir.path() / "metrics.csv").string();
  test::expect_error([&] { CsvLog log(dir.path(), {"loss", "grad_norm"}, int64_t{0}); }, file, "header");
  test::expect_error([&] { CsvLog log(dir.path(), {"loss"}, int64_t{0}); }, file, "step,loss,lr");
  // A broken row before the resume step is an error too, not skipped.
  test::write_bytes(file, "step,loss,lr\n0,1,2\nx,1,2\n");
  test::expect_error([&] { CsvLog log(dir.path(), {"loss", "lr"}, int64_t{10}); }, file, "line 3");
  test::write_bytes(file, "step,loss,lr\n0,1\n");
  test::expect_error([&] { CsvLog log(dir.path(), {"loss", "lr"}, int64_t{10}); }, file, "line 2");
}

TEST(ScalarLogCsv, BadColumnNames) {
  ScratchDir dir;
  for (const auto& bad : std::vector<std::vector<std::string>>{{"a,b"}, {""}, {"step"}, {"a", "a"}, {"x\ny"}})
    EXPECT_THROW(CsvLog(dir.path(), bad), trig::Error);
}

TEST(ScalarLogCsv, StrictReading) {
  ScratchDir dir;
  const auto file = dir / "m.csv";
  const auto bad = [&](const std::string& text, const std::string& line, const std::string& word) {
    test::write_bytes(file, text);
    try {
      read_csv_columns(file);
      ADD_FAILURE() << "no error for: " << text;
    } catch (const trig::Error& e) {
      EXPECT_EQ(e.file(), file.string());
      EXPECT_EQ(e.field(), line) << e.what();
      EXPECT_NE(std::string(e.what()).find(word), std::string::npos) << e.what();
    }
  };
  bad("step,a\n1,2\n3\n", "line 3", "1 fields");
  bad("step,a\n1,2,4\n", "line 2", "3 fields");
  bad("step,a\n1,abc\n", "line 2", "'abc' is not a number");
  bad("step,a\n1, 2\n", "line 2", "not a number");
  bad("step,a\n1,2x\n", "line 2", "not a number");
  bad("step,a\n\n1,2\n", "line 2", "empty line");
  bad("", "line 1", "no header");
  bad("step,a,a\n", "line 1", "duplicate");
  bad("step,,a\n", "line 1", "empty column name");
  // A last row without a line break, CRLF line ends and "nan" are all fine.
  test::write_bytes(file, "step,a\r\n1,2\r\n3,nan");
  const auto cols = read_csv_columns(file);
  EXPECT_EQ(cols.at("step"), (std::vector<double>{1, 3}));
  EXPECT_TRUE(std::isnan(cols.at("a")[1]));
  test::expect_error([&] { read_csv_columns(dir / "missing.csv"); }, "missing.csv", "");
}

// ---- plots -----------------------------------------------------------------------------------------

// Pixels within `tol` of a BGR colour.
int count_near(const cv::Mat& image, const cv::Scalar& colour, int tol) {
  int n = 0;
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      const auto p = image.at<cv::Vec3b>(y, x);
      bool near = true;
      for (int c = 0; c < 3; ++c) near &= std::abs(p[c] - static_cast<int>(colour[c])) <= tol;
      n += near;
    }
  return n;
}

TEST(ScalarLogPlot, CurvesPng) {
  ScratchDir dir;
  io::PlotSeries a{"train", {}, {}}, b{"val", {}, {}};
  for (int i = 0; i <= 200; ++i) {
    a.xs.push_back(i * 10);
    a.ys.push_back(2.0 * std::exp(-i / 40.0) + 1e-3);
  }
  a.ys[50] = std::nan("");  // skipped
  a.ys[51] = -1.0;          // skipped with log_y
  for (int i = 0; i <= 10; ++i) {
    b.xs.push_back(i * 200);
    b.ys.push_back(1.5 * std::exp(-i / 2.0) + 0.01);
  }
  for (bool log_y : {true, false}) {
    const auto png = dir / (log_y ? "log.png" : "linear.png");
    io::plot_curves(png, {a, b}, "Loss", "step", "loss", log_y);
    const cv::Mat image = cv::imread(png.string(), cv::IMREAD_COLOR);
    ASSERT_FALSE(image.empty()) << png;
    EXPECT_EQ(image.cols, 640);
    EXPECT_EQ(image.rows, 480);
    EXPECT_GT(count_near(image, cv::Scalar(255, 255, 255), 0), image.total() / 2);  // mostly background
    EXPECT_GT(count_near(image, cv::Scalar(0, 0, 0), 60), 500);                     // axes and text
    EXPECT_GT(count_near(image, io::kPlotColours[0], 40), 300) << "first series";
    EXPECT_GT(count_near(image, io::kPlotColours[1], 40), 100) << "second series";
  }
  // Nothing to draw still gives a picture; mismatched lengths are an error naming file and series.
  io::plot_curves(dir / "empty.png", {}, "nothing", "x", "y", true);
  EXPECT_EQ(cv::imread((dir / "empty.png").string()).cols, 640);
  io::PlotSeries broken{"broken", {1, 2, 3}, {1, 2}};
  test::expect_error([&] { io::plot_curves(dir / "bad.png", {broken}, "t", "x", "y", false); }, "bad.png", "broken");
  EXPECT_FALSE(std::filesystem::exists(dir / "bad.png"));
}

TEST(ScalarLogPlot, LossCurveFromCsv) {
  ScratchDir dir;
  {
    CsvLog log(dir.path(), {"loss", "val_loss", "lr"});
    for (int s = 0; s < 100; ++s) {
      std::map<std::string, double> v{{"loss", 3.0 / (s + 1)}, {"lr", 1e-4}};
      if (s % 10 == 0) v["val_loss"] = 2.0 / (s + 1);  // sparse column: empty cells between
      log.append(s, v);
    }
  }
  const auto csv = dir / "metrics.csv";
  plot_loss_curve(csv, dir / "loss.png", {"loss", "val_loss"});
  const cv::Mat image = cv::imread((dir / "loss.png").string(), cv::IMREAD_COLOR);
  ASSERT_EQ(image.cols, 640);
  ASSERT_EQ(image.rows, 480);
  EXPECT_GT(count_near(image, io::kPlotColours[0], 40), 300);
  EXPECT_GT(count_near(image, io::kPlotColours[1], 40), 100);  // joined across the empty cells
  // With smoothing, a trailing-mean series follows each column that has enough values: loss (0), its
  // mean (1), val_loss (2; 10 values, too few for a mean of 10).
  plot_loss_curve(csv, dir / "smooth.png", {"loss", "val_loss"}, 10);
  const cv::Mat smooth = cv::imread((dir / "smooth.png").string(), cv::IMREAD_COLOR);
  EXPECT_GT(count_near(smooth, io::kPlotColours[1], 40), 300);
  EXPECT_GT(count_near(smooth, io::kPlotColours[2], 40), 100);
  EXPECT_LT(count_near(image, io::kPlotColours[2], 40), 20) << "no third series without smoothing";
  plot_loss_curve(csv, dir / "all.png", {});
  EXPECT_TRUE(std::filesystem::exists(dir / "all.png"));
  test::expect_error([&] { plot_loss_curve(csv, dir / "x.png", {"nope"}); }, "metrics.csv", "nope");
}

}  // namespace
}  // namespace trig::train
