#pragma once
// Waymo Open Dataset v1 (perception), read natively (reference/datasets.md §3): a segment is one
// TFRecord file of serialized `waymo.open_dataset.Frame` protobufs (10 Hz). Pieces, bottom up:
//   * CRC32C (Castagnoli, table-driven, slicing-by-8) and TFRecord framing: uint64 length, masked
//     CRC32C of the length, data, masked CRC32C of the data — both CRCs are checked.
//   * A protobuf wire-format reader (varint, 64-bit, length-delimited, 32-bit; unknown fields skipped,
//     every read bounds-checked) and a decoder of just the Frame fields needed here, by field number.
//   * Range images (zlib-compressed MatrixFloat) → points in the vehicle frame, the official
//     frame_utils / range_image_utils algorithm (§3.4), TOP's per-pixel poses included.
//   * The scene: cameras in DVGT's order FRONT, FRONT_LEFT, FRONT_RIGHT, SIDE_LEFT, SIDE_RIGHT; every
//     5th frame (10 Hz → 2 Hz); images undistorted with the calibration's k1 k2 p1 p2 k3 keeping K.
//
// Frames and axes. Waymo camera frames are x forward, y left, z up; OpenCV's are x right, y down, z
// forward. ego_from_cam = vehicle_from_waymo_cam (CameraCalibration.extrinsic) · waymo_cam_from_opencv.
// world_from_ego[t] = Frame.pose. Depth for camera c projects the frame's LiDAR points (vehicle frame at
// the frame time) with cam_from_vehicle = inv(ego_from_cam) · inv(CameraImage.pose) · Frame.pose, i.e.
// through the vehicle pose at the camera's own time, then K; z ∈ (1,150) m, nearest per pixel.
//
// Reader type "waymo". ReaderOptions:
//   root   a folder searched recursively for *.tfrecord files (sorted by path), or one .tfrecord file.
//   split  "" = all; a subfolder name of root (e.g. "training", "validation": the official layout); or
//          a text file listing segment context names (e.g. "1071392229495085036_1844_790_1864_790"),
//          one per line, '#' comments; a file matches when its name contains the context name.
//   max_scenes  0 = all.
//   extra  cameras     comma list of camera names (default the five, DVGT's order).
//          frame_step  keep every n-th record (default 5).
//          lasers      "TOP" (default, as DVGT), "all", or a comma list of TOP FRONT SIDE_LEFT SIDE_RIGHT REAR.
//          returns     "both" (default, as DVGT: both returns merged) | "first".
//   Unknown extra keys are errors.
//
// Opening a segment checks the framing of every record (lengths, length CRCs) and decodes the kept
// frames' structure (calibrations, poses, where the JPEGs and range images lie); the data CRC of a kept
// record is checked the first time one of its views is read (so that opening hundreds of ~1 GB segments
// does not read them all), and at once when its structure fails to decode. Every failure is a
// trig::Error naming the file, the record index and the field.

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {

// Registers reader type "waymo".
void register_waymo_reader();

namespace waymo {

// ---- CRC32C and TFRecord ---------------------------------------------------------------------------

// CRC32C (Castagnoli; reflected polynomial 0x82F63B78, init and final xor 0xFFFFFFFF) of `size` bytes,
// continuing from a previous result `crc` (0 to start): crc32c("123456789") = 0xE3069283.
uint32_t crc32c(const void* data, size_t size, uint32_t crc = 0);
// TFRecord's masked CRC: ((c >> 15) | (c << 17)) + 0xA282EAD8 of c = crc32c(data).
uint32_t masked_crc32c(const void* data, size_t size);

// One record of a TFRecord file: where its data lie.
struct RecordSpan {
  uint64_t offset = 0;  // of the data, from the start of the file
  uint64_t size = 0;
};

// Scans the framing of a TFRecord file held in memory: every record must be complete and its length
// CRC must match; with `check_data`, each data CRC too. Errors name `file` and the record index.
std::vector<RecordSpan> scan_tfrecord(const uint8_t* data, size_t size, const std::string& file, bool check_data = true);
// Checks the data CRC of one record found by scan_tfrecord.
void check_record_crc(const uint8_t* file_data, size_t file_size, const RecordSpan& record, size_t index,
                      const std::string& file);
// The framed bytes of one record holding `payload` (for writing TFRecord files).
std::string tfrecord_record(std::string_view payload);

// ---- protobuf wire format --------------------------------------------------------------------------

enum class WireType : uint8_t { kVarint = 0, kFixed64 = 1, kBytes = 2, kFixed32 = 5 };

// Iterates over the fields of one serialized message. Errors (bad or truncated varint, length past the
// end, group or invalid wire types, field number 0) are trig::Errors naming `file` and `where`
// (e.g. "record 3: Frame.images[1]"), never reads out of bounds.
class WireReader {
 public:
  WireReader(std::string_view bytes, const std::string& file, std::string where);
  // Advances to the next field; false at the end of the message.
  bool next();
  uint32_t number() const { return number_; }
  WireType wire() const { return wire_; }

  // The current field's value; each checks the wire type, `name` names the field in errors.
  uint64_t varint(const char* name) const;
  double fixed_double(const char* name) const;
  float fixed_float(const char* name) const;
  std::string_view bytes(const char* name) const;
  // Repeated scalars, packed (one length-delimited field) or not (one field per value).
  void append_doubles(const char* name, std::vector<double>& out) const;
  void append_floats(const char* name, std::vector<float>& out) const;
  void append_varints(const char* name, std::vector<int64_t>& out) const;
  // A reader of the embedded message in the current (length-delimited) field.
  WireReader message(const char* name, const std::string& suffix = "") const;

  const std::string& file() const { return *file_; }
  const std::string& where() const { return where_; }
  [[noreturn]] void fail(const char* name, const std::string& why) const;

 private:
  uint64_t read_varint(const char* what);
  void expect(WireType type, const char* name) const;

  const uint8_t* begin_;
  const uint8_t* end_;
  const uint8_t* pos_;
  const std::string* file_;
  std::string where_;
  uint32_t number_ = 0;
  WireType wire_ = WireType::kVarint;
  uint64_t value_ = 0;
  std::string_view bytes_;
};

// ---- Frame (only the fields needed; string_views point into the parsed bytes) ----------------------

enum CameraName { kUnknownCamera = 0, kFront = 1, kFrontLeft = 2, kFrontRight = 3, kSideLeft = 4, kSideRight = 5 };
enum LaserName { kUnknownLaser = 0, kTop = 1, kLaserFront = 2, kLaserSideLeft = 3, kLaserSideRight = 4, kLaserRear = 5 };
// "FRONT", ... / "TOP", ...; "UNKNOWN(n)" otherwise.
std::string camera_name(int64_t id);
std::string laser_name(int64_t id);

struct CameraCalibration {
  int64_t name = 0;
  std::vector<double> intrinsic;  // f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3
  std::vector<double> extrinsic;  // vehicle_from_camera, 16 values row-major (empty when absent)
  int64_t width = 0, height = 0;
};

struct LaserCalibration {
  int64_t name = 0;
  std::vector<double> beam_inclinations;  // radians, may be empty (then min/max are used)
  double beam_inclination_min = 0, beam_inclination_max = 0;
  std::vector<double> extrinsic;  // vehicle_from_laser, 16 values row-major (empty when absent)
};

struct CameraImage {
  int64_t name = 0;
  std::string_view image;    // JPEG
  std::vector<double> pose;  // world_from_vehicle at pose_timestamp, 16 values (empty when absent)
  double pose_timestamp = 0;
};

struct RangeImage {
  std::string_view range_image_compressed;       // zlib(MatrixFloat [H,W,4]); empty when absent
  std::string_view range_image_pose_compressed;  // zlib(MatrixFloat [H,W,6]) (TOP, first return)
};

struct Laser {
  int64_t name = 0;
  RangeImage ri_return1, ri_return2;
};

struct Frame {
  std::string context_name;
  std::vector<CameraCalibration> camera_calibrations;
  std::vector<LaserCalibration> laser_calibrations;
  int64_t timestamp_micros = 0;
  std::vector<double> pose;  // world_from_vehicle, 16 values (empty when absent)
  std::vector<CameraImage> images;
  std::vector<Laser> lasers;
};

// Decodes a serialized Frame (record `record` of `file`, for errors). A Transform with neither 0 nor 16
// values, an intrinsic with other than 9 values and every wire-format problem are errors.
Frame parse_frame(std::string_view bytes, const std::string& file, int64_t record);

// A decoded MatrixFloat: shape (MatrixShape.dims) and row-major data.
struct MatrixFloat {
  std::vector<int64_t> shape;
  std::vector<float> data;
};
// zlib-inflates `compressed` and decodes the MatrixFloat in it; the shape must be 3-D and match the
// data size. Errors name `file` and `where` (e.g. "record 0: Frame.lasers[0].ri_return1.range_image_compressed").
MatrixFloat decode_matrix_float(std::string_view compressed, const std::string& file, const std::string& where);

// Row-major 16 values → 4×4.
Eigen::Matrix4d to_matrix(const std::vector<double>& row_major16);

// Points [N,3] float64 in the vehicle frame from one range image [H,W,C≥1] (channel 0 = range, > 0
// valid) of a laser with `calibration`. `pixel_pose` [H,W,6] (roll, pitch, yaw, x, y, z of
// world_from_vehicle per pixel; TOP only) and `world_from_vehicle` (Frame.pose) move each point to
// the vehicle frame at the frame time, as the official code does; pass nullptr for none.
at::Tensor range_image_to_points(const MatrixFloat& range_image, const LaserCalibration& calibration,
                                 const MatrixFloat* pixel_pose, const Eigen::Matrix4d* world_from_vehicle,
                                 const std::string& file, const std::string& where);

// waymo_cam_from_opencv: maps OpenCV camera coordinates (x right, y down, z forward) to Waymo camera
// coordinates (x forward, y left, z up): (x, y, z)_cv → (z, −x, −y)_waymo.
const Eigen::Matrix4d& waymo_cam_from_opencv();
// K = [[f_u, 0, c_u], [0, f_v, c_v], [0, 0, 1]] and the OpenCV distortion (k1, k2, p1, p2, k3).
Eigen::Matrix3d intrinsic_matrix(const CameraCalibration& calibration);
std::vector<double> distortion_coeffs(const CameraCalibration& calibration);

// ---- reader ----------------------------------------------------------------------------------------

struct Options {
  std::vector<int64_t> cameras{kFront, kFrontLeft, kFrontRight, kSideLeft, kSideRight};
  int64_t frame_step = 5;
  std::vector<int64_t> lasers{kTop};
  bool both_returns = true;
};
// Reads and checks the reader-specific `extra` settings (unknown keys are errors).
Options parse_options(const ReaderOptions& options);

// Opens one segment (.tfrecord).
ScenePtr open_segment(const std::filesystem::path& path, const Options& options);

// All segments per ReaderOptions (see the top of this file).
std::vector<ScenePtr> open_dataset(const ReaderOptions& options);

}  // namespace waymo
}  // namespace trig::data
