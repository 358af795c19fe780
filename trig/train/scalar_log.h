#pragma once
// Scalar training logs (DESIGN §7): a CSV file (metrics.csv, one row per logged step) that survives a
// resume without duplicated rows, a TensorBoard event file written without TensorFlow (TFRecord
// framing around hand-encoded `tensorflow.Event` protobufs), and a PNG of the loss curves.
// Neither class is thread-safe; one process (rank 0) owns a log folder.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace trig::train {

// `<dir>/metrics.csv`: the header `step,<columns...>`, then one row per append(). Values are written
// in the shortest form that reads back to the same double ("nan", "inf" for non-finite ones); a column
// without a value in a row is left empty. Names are non-empty, unique, not "step", and have no ',', '"'
// or line break.
class CsvLog {
 public:
  // Creates `dir`. Without `resume_step` the file is started anew (an old one is replaced). With it, an
  // existing file must have exactly this header (trig::Error naming the file otherwise), and its rows
  // with step >= *resume_step are dropped, as is a last line cut short by a crash; a missing file is
  // started anew.
  CsvLog(const std::filesystem::path& dir, std::vector<std::string> columns,
         std::optional<int64_t> resume_step = std::nullopt);
  ~CsvLog();
  CsvLog(const CsvLog&) = delete;
  CsvLog& operator=(const CsvLog&) = delete;

  // Writes one row and flushes it. A name that is not a column is a trig::Error.
  void append(int64_t step, const std::map<std::string, double>& values);

  const std::filesystem::path& path() const { return path_; }
  const std::vector<std::string>& columns() const { return columns_; }  // without "step"

 private:
  std::filesystem::path path_;
  std::vector<std::string> columns_;
  std::FILE* file_ = nullptr;
};

// Every column of a CSV file with a header line (as CsvLog writes it): name -> values in row order;
// an empty cell is NaN. Strict: an empty or duplicate name, a row whose field count differs from the
// header's, or a cell that is not a number is a trig::Error naming the file and the line.
std::map<std::string, std::vector<double>> read_csv_columns(const std::filesystem::path& path);

// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), as TFRecord framing uses it.
uint32_t crc32c(const void* data, std::size_t size);
// TFRecord's masked form: ((crc >> 15) | (crc << 17)) + 0xa282ead8.
uint32_t masked_crc32c(const void* data, std::size_t size);

// A TensorBoard event file `<dir>/events.out.tfevents.<unix seconds>.<hostname>.<pid>.<n>` (n = 0,
// or the next free number). Each record is: uint64 length (little-endian), masked CRC-32C of those 8
// bytes, the serialized Event, masked CRC-32C of the Event. The first Event carries file_version
// "brain.Event:2"; each add_scalars() writes one Event whose Summary has one simple_value per entry.
class TensorBoardWriter {
 public:
  // Creates `dir` and the file. With `resume_step`, the next record is a SessionLog START at that step,
  // which tells TensorBoard to drop the values with step >= it from the earlier files of the run.
  explicit TensorBoardWriter(const std::filesystem::path& dir, std::optional<int64_t> resume_step = std::nullopt);
  ~TensorBoardWriter();
  TensorBoardWriter(const TensorBoardWriter&) = delete;
  TensorBoardWriter& operator=(const TensorBoardWriter&) = delete;

  // One Event at `step` (tag = key, value stored as float) and flushes it; `wall_time` in seconds
  // since the Unix epoch (the first overload uses the current time). An empty map writes nothing.
  void add_scalars(int64_t step, const std::map<std::string, double>& values);
  void add_scalars(int64_t step, const std::map<std::string, double>& values, double wall_time);
  void flush();

  const std::filesystem::path& path() const { return path_; }

 private:
  void write_record(std::string_view event);
  std::filesystem::path path_;
  std::FILE* file_ = nullptr;
};

// Seconds since the Unix epoch, with sub-second resolution.
double unix_time_now();

// Draws columns of a CsvLog file against its step column (log y, empty cells skipped) into `png`;
// empty `columns` means every column but "step". A column that is not in the file is a trig::Error.
// With smooth > 1, each column with more than 2·smooth values also gets its trailing mean over the
// last `smooth` values ("<name> (mean of N)"), which shows the trend of a noisy loss.
void plot_loss_curve(const std::filesystem::path& csv, const std::filesystem::path& png,
                     const std::vector<std::string>& columns, int64_t smooth = 0);

}  // namespace trig::train
