#include "trig/train/scalar_log.h"

#include <fcntl.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <set>

#include "trig/core/error.h"
#include "trig/io/file.h"
#include "trig/io/plot.h"

namespace trig::train {
namespace {

std::string errno_text() { return std::strerror(errno); }

// ---- CSV -------------------------------------------------------------------------------------------

struct CsvLine {
  std::string_view text;  // without the line break (and a trailing '\r')
  int64_t number = 0;     // 1-based
  bool terminated = true;  // false: the file ends without a line break after it
};

std::vector<CsvLine> split_lines(std::string_view all) {
  std::vector<CsvLine> lines;
  size_t start = 0;
  int64_t number = 1;
  while (start < all.size()) {
    const size_t end = all.find('\n', start);
    CsvLine line;
    line.number = number++;
    line.terminated = end != std::string_view::npos;
    line.text = all.substr(start, (line.terminated ? end : all.size()) - start);
    if (!line.text.empty() && line.text.back() == '\r') line.text.remove_suffix(1);
    lines.push_back(line);
    if (!line.terminated) break;
    start = end + 1;
  }
  return lines;
}

std::vector<std::string_view> split_fields(std::string_view line) {
  std::vector<std::string_view> fields;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    fields.push_back(line.substr(start, comma == std::string_view::npos ? std::string_view::npos : comma - start));
    if (comma == std::string_view::npos) return fields;
    start = comma + 1;
  }
}

std::string line_field(const CsvLine& line) { return "line " + std::to_string(line.number); }

// The fields of a data row, checked against the header's field count.
std::vector<std::string_view> row_fields(const CsvLine& line, size_t expected, const std::string& file) {
  auto fields = split_fields(line.text);
  TRIG_CHECK(!line.text.empty(), file, line_field(line), "empty line");
  TRIG_CHECK(fields.size() == expected, file, line_field(line), "has ", fields.size(), " fields, the header has ",
             expected);
  return fields;
}

// An empty cell is NaN; otherwise the whole cell must be a number (from_chars: no spaces, no '+').
double parse_cell(std::string_view cell, const std::string& column, const CsvLine& line, const std::string& file) {
  if (cell.empty()) return std::nan("");
  double v = 0;
  const auto [end, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), v);
  TRIG_CHECK(ec == std::errc() && end == cell.data() + cell.size(), file, line_field(line), "column '", column,
             "': '", cell, "' is not a number");
  return v;
}

int64_t parse_step(std::string_view cell, const CsvLine& line, const std::string& file) {
  int64_t v = 0;
  const auto [end, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), v);
  TRIG_CHECK(!cell.empty() && ec == std::errc() && end == cell.data() + cell.size(), file, line_field(line),
             "step '", cell, "' is not an integer");
  return v;
}

std::string format_value(double v) {
  if (std::isnan(v)) return "nan";  // never "-nan"
  char buf[64];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof(buf), v);  // shortest exact round trip
  return std::string(buf, ec == std::errc() ? end : buf);
}

// ---- protobuf and TFRecord ---------------------------------------------------------------------------

constexpr std::array<uint32_t, 256> make_crc32c_table() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr auto kCrc32cTable = make_crc32c_table();

// Wire types of the protobuf encoding.
constexpr int kVarint = 0, kFixed64 = 1, kLengthDelimited = 2, kFixed32 = 5;

void put_varint(std::string& out, uint64_t v) {
  while (v >= 0x80) {
    out.push_back(static_cast<char>((v & 0x7F) | 0x80));
    v >>= 7;
  }
  out.push_back(static_cast<char>(v));
}

void put_key(std::string& out, int field, int wire_type) {
  put_varint(out, (static_cast<uint64_t>(field) << 3) | static_cast<uint64_t>(wire_type));
}

void put_le(std::string& out, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}

void put_double(std::string& out, int field, double v) {
  uint64_t bits = 0;
  std::memcpy(&bits, &v, sizeof(bits));
  put_key(out, field, kFixed64);
  put_le(out, bits, 8);
}

void put_float(std::string& out, int field, float v) {
  uint32_t bits = 0;
  std::memcpy(&bits, &v, sizeof(bits));
  put_key(out, field, kFixed32);
  put_le(out, bits, 4);
}

void put_bytes(std::string& out, int field, std::string_view bytes) {
  put_key(out, field, kLengthDelimited);
  put_varint(out, bytes.size());
  out.append(bytes);
}

// Event fields: wall_time = 1, step = 2, then one of file_version = 3, summary = 5, session_log = 7.
std::string event_header(double wall_time, int64_t step) {
  std::string e;
  put_double(e, 1, wall_time);
  if (step != 0) {  // proto3: a zero scalar is left out
    put_key(e, 2, kVarint);
    put_varint(e, static_cast<uint64_t>(step));  // two's complement, as int64 fields are encoded
  }
  return e;
}

std::string host_name() {
  char buf[256] = {};
  if (gethostname(buf, sizeof(buf) - 1) != 0 || buf[0] == '\0') return "localhost";
  std::string name(buf);
  for (char& ch : name)
    if (ch == '/') ch = '_';  // stays one path component
  return name;
}

}  // namespace

// ---- CsvLog ----------------------------------------------------------------------------------------

CsvLog::CsvLog(const std::filesystem::path& dir, std::vector<std::string> columns, std::optional<int64_t> resume_step)
    : path_(dir / "metrics.csv"), columns_(std::move(columns)) {
  const std::string file = path_.string();
  std::set<std::string> seen;
  std::string header = "step";
  for (const auto& c : columns_) {
    TRIG_CHECK(!c.empty() && c.find_first_of(",\"\r\n") == std::string::npos, file, "column '" + c + "'",
               "a column name must be non-empty without ',', '\"' or a line break");
    TRIG_CHECK(c != "step" && seen.insert(c).second, file, "column '" + c + "'", "duplicate column");
    header += "," + c;
  }
  header += "\n";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  TRIG_CHECK(!ec, dir.string(), "", "cannot create the folder: ", ec.message());

  std::string content = header;
  if (resume_step && std::filesystem::exists(path_)) {
    const std::string old = io::read_file(path_);
    const auto lines = split_lines(old);
    TRIG_CHECK(!lines.empty() && lines[0].terminated && std::string(lines[0].text) + "\n" == header, file, "header",
               "is '", lines.empty() ? std::string_view() : lines[0].text, "', expected '",
               std::string_view(header).substr(0, header.size() - 1), "' (a resumed run logs the same columns)");
    for (size_t i = 1; i < lines.size(); ++i) {
      if (!lines[i].terminated) break;  // a row cut short by a crash
      const auto fields = row_fields(lines[i], columns_.size() + 1, file);
      if (parse_step(fields[0], lines[i], file) >= *resume_step) continue;
      for (size_t k = 1; k < fields.size(); ++k) parse_cell(fields[k], columns_[k - 1], lines[i], file);
      content.append(lines[i].text).push_back('\n');
    }
  }
  io::write_file_atomic(path_, content);
  file_ = std::fopen(file.c_str(), "ab");
  TRIG_CHECK(file_ != nullptr, file, "", "cannot open for appending: ", errno_text());
}

CsvLog::~CsvLog() {
  if (file_) std::fclose(file_);
}

void CsvLog::append(int64_t step, const std::map<std::string, double>& values) {
  std::vector<const double*> row(columns_.size(), nullptr);
  size_t matched = 0;
  for (size_t i = 0; i < columns_.size(); ++i) {
    const auto it = values.find(columns_[i]);
    if (it != values.end()) {
      row[i] = &it->second;
      ++matched;
    }
  }
  if (matched != values.size()) {
    for (const auto& kv : values) {
      bool known = false;
      for (const auto& c : columns_) known |= c == kv.first;
      TRIG_CHECK(known, path_.string(), kv.first, "not a column of this log");
    }
  }
  std::string line = std::to_string(step);
  for (const double* v : row) {
    line.push_back(',');
    if (v) line += format_value(*v);
  }
  line.push_back('\n');
  TRIG_CHECK(std::fwrite(line.data(), 1, line.size(), file_) == line.size() && std::fflush(file_) == 0,
             path_.string(), "", "write failed: ", errno_text());
}

std::map<std::string, std::vector<double>> read_csv_columns(const std::filesystem::path& path) {
  const std::string file = path.string();
  const std::string all = io::read_file(path);
  const auto lines = split_lines(all);
  TRIG_CHECK(!lines.empty() && !lines[0].text.empty(), file, "line 1", "no header");
  std::vector<std::string> names;
  std::map<std::string, std::vector<double>> columns;
  for (auto name : split_fields(lines[0].text)) {
    TRIG_CHECK(!name.empty(), file, "line 1", "empty column name");
    TRIG_CHECK(columns.emplace(std::string(name), std::vector<double>()).second, file, "line 1", "duplicate column '",
               name, "'");
    names.emplace_back(name);
  }
  for (size_t i = 1; i < lines.size(); ++i) {
    const auto fields = row_fields(lines[i], names.size(), file);
    for (size_t k = 0; k < fields.size(); ++k)
      columns[names[k]].push_back(parse_cell(fields[k], names[k], lines[i], file));
  }
  return columns;
}

// ---- TensorBoard -----------------------------------------------------------------------------------

uint32_t crc32c(const void* data, std::size_t size) {
  const auto* p = static_cast<const uint8_t*>(data);
  uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < size; ++i) c = kCrc32cTable[(c ^ p[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

uint32_t masked_crc32c(const void* data, std::size_t size) {
  const uint32_t c = crc32c(data, size);
  return ((c >> 15) | (c << 17)) + 0xa282ead8u;
}

double unix_time_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

TensorBoardWriter::TensorBoardWriter(const std::filesystem::path& dir, std::optional<int64_t> resume_step) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  TRIG_CHECK(!ec, dir.string(), "", "cannot create the folder: ", ec.message());
  const double now = unix_time_now();
  const std::string stem = "events.out.tfevents." + std::to_string(static_cast<int64_t>(now)) + "." + host_name() +
                           "." + std::to_string(getpid()) + ".";
  // O_EXCL: a second writer in the same second and process takes the next number, never the same file.
  int fd = -1;
  for (int n = 0; fd < 0 && n < 1000; ++n) {
    path_ = dir / (stem + std::to_string(n));
    fd = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0 && errno != EEXIST) break;
  }
  TRIG_CHECK(fd >= 0, path_.string(), "", "cannot create the event file: ", errno_text());
  file_ = ::fdopen(fd, "wb");
  if (!file_) {
    const std::string reason = errno_text();
    ::close(fd);
    TRIG_FAIL(path_.string(), "", "cannot open the event file: ", reason);
  }
  std::string version = event_header(now, 0);
  put_bytes(version, 3, "brain.Event:2");
  write_record(version);
  if (resume_step) {
    std::string session;
    put_key(session, 1, kVarint);  // SessionLog.status = START (1)
    put_varint(session, 1);
    std::string event = event_header(now, *resume_step);
    put_bytes(event, 7, session);
    write_record(event);
  }
  flush();
}

TensorBoardWriter::~TensorBoardWriter() {
  if (file_) std::fclose(file_);
}

void TensorBoardWriter::add_scalars(int64_t step, const std::map<std::string, double>& values) {
  add_scalars(step, values, unix_time_now());
}

void TensorBoardWriter::add_scalars(int64_t step, const std::map<std::string, double>& values, double wall_time) {
  if (values.empty()) return;
  std::string summary;  // Summary { repeated Value value = 1 }, Value { string tag = 1; float simple_value = 2 }
  for (const auto& [tag, v] : values) {
    std::string value;
    put_bytes(value, 1, tag);
    put_float(value, 2, static_cast<float>(v));
    put_bytes(summary, 1, value);
  }
  std::string event = event_header(wall_time, step);
  put_bytes(event, 5, summary);
  write_record(event);
  flush();
}

void TensorBoardWriter::write_record(std::string_view event) {
  std::string record;
  put_le(record, event.size(), 8);
  put_le(record, masked_crc32c(record.data(), 8), 4);
  record.append(event);
  put_le(record, masked_crc32c(event.data(), event.size()), 4);
  TRIG_CHECK(std::fwrite(record.data(), 1, record.size(), file_) == record.size(), path_.string(), "",
             "write failed: ", errno_text());
}

void TensorBoardWriter::flush() {
  TRIG_CHECK(std::fflush(file_) == 0, path_.string(), "", "write failed: ", errno_text());
}

// ---- plot ------------------------------------------------------------------------------------------

void plot_loss_curve(const std::filesystem::path& csv, const std::filesystem::path& png,
                     const std::vector<std::string>& columns, int64_t smooth) {
  const auto table = read_csv_columns(csv);
  const auto step = table.find("step");
  TRIG_CHECK(step != table.end(), csv.string(), "step", "no step column");
  std::vector<std::string> names = columns;
  if (names.empty())
    for (const auto& kv : table)
      if (kv.first != "step") names.push_back(kv.first);
  std::vector<io::PlotSeries> series;
  for (const auto& name : names) {
    const auto it = table.find(name);
    TRIG_CHECK(it != table.end(), csv.string(), name, "no such column");
    series.push_back({name, step->second, it->second});
    std::vector<double> xs, ys;  // the finite values, in order
    for (size_t i = 0; i < it->second.size(); ++i)
      if (std::isfinite(it->second[i]) && std::isfinite(step->second[i])) {
        xs.push_back(step->second[i]);
        ys.push_back(it->second[i]);
      }
    if (smooth > 1 && static_cast<int64_t>(ys.size()) > 2 * smooth) {
      io::PlotSeries mean{name + " (mean of " + std::to_string(smooth) + ")", {}, {}};
      double sum = 0;
      for (size_t i = 0; i < ys.size(); ++i) {
        sum += ys[i];
        if (i >= static_cast<size_t>(smooth)) sum -= ys[i - static_cast<size_t>(smooth)];
        if (i + 1 >= static_cast<size_t>(smooth)) {
          mean.xs.push_back(xs[i]);
          mean.ys.push_back(sum / static_cast<double>(smooth));
        }
      }
      series.push_back(std::move(mean));
    }
  }
  io::plot_curves(png, series, "Training curves: " + csv.parent_path().filename().string(), "step", "value", true);
}

}  // namespace trig::train
