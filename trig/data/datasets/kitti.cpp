#include "trig/data/datasets/kitti.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <regex>
#include <sstream>

#include "trig/core/error.h"
#include "trig/core/profiling.h"
#include "trig/data/datasets/reader_support.h"
#include "trig/data/lidar.h"
#include "trig/geometry/transform.h"
#include "trig/io/file.h"
#include "trig/io/image.h"

namespace fs = std::filesystem;

namespace trig::data {
namespace {

using reader_support::ExtraOptions;
using reader_support::SceneSelection;

// Splits on blanks; every token must be a finite number.
bool parse_numbers(const std::string& text, std::vector<double>& out, std::string& bad) {
  std::istringstream in(text);
  std::string token;
  out.clear();
  while (in >> token) {
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    if (end != token.c_str() + token.size() || !std::isfinite(v)) {
      bad = token;
      return false;
    }
    out.push_back(v);
  }
  return true;
}

std::string frame_file(int64_t number, const char* ext) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%010lld.%s", static_cast<long long>(number), ext);
  return buf;
}

Eigen::Matrix3d rotation_from(const KittiCalibFile& f, const std::string& key) {
  const auto v = f.numbers(key, 9);
  Eigen::Matrix3d R;
  for (int i = 0; i < 9; ++i) R(i / 3, i % 3) = v[i];
  TRIG_CHECK((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-4 &&
                 std::abs(R.determinant() - 1) < 1e-4,
             f.file(), key, "is not a rotation matrix");
  return R;
}

Eigen::Matrix4d rigid_from(const KittiCalibFile& f, const std::string& r_key, const std::string& t_key) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = rotation_from(f, r_key);
  const auto t = f.numbers(t_key, 3);
  T.topRightCorner<3, 1>() = Eigen::Vector3d(t[0], t[1], t[2]);
  return T;
}

}  // namespace

const std::vector<std::string>& kitti_camera_names() {
  static const std::vector<std::string> names = {"image_02", "image_03"};
  return names;
}

// ---- text files ----------------------------------------------------------------------------------

KittiCalibFile::KittiCalibFile(const fs::path& path) : file_(path.string()) {
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(path, ec), file_, "", "calibration file not found");
  std::istringstream in(io::read_file(path));
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    const auto colon = line.find(':');
    TRIG_CHECK(colon != std::string::npos && colon > 0, file_, "line " + std::to_string(number),
               "expected 'key: values', got '", line.substr(0, 60), "'");
    const std::string key = line.substr(0, colon);
    TRIG_CHECK(values_.emplace(key, line.substr(colon + 1)).second, file_, key, "appears twice");
  }
}

std::vector<double> KittiCalibFile::numbers(const std::string& key, size_t count) const {
  const auto it = values_.find(key);
  TRIG_CHECK(it != values_.end(), file_, key, "required key is missing");
  std::vector<double> out;
  std::string bad;
  TRIG_CHECK(parse_numbers(it->second, out, bad), file_, key, "'", bad, "' is not a number");
  TRIG_CHECK(out.size() == count, file_, key, "expected ", count, " numbers, got ", out.size());
  return out;
}

KittiCalibration read_kitti_calibration(const fs::path& date_dir) {
  const KittiCalibFile cam(date_dir / "calib_cam_to_cam.txt");
  const KittiCalibFile velo(date_dir / "calib_velo_to_cam.txt");
  const KittiCalibFile imu(date_dir / "calib_imu_to_velo.txt");
  KittiCalibration c;
  c.R_rect_00 = rotation_from(cam, "R_rect_00");
  c.cam0_from_velo = rigid_from(velo, "R", "T");
  c.velo_from_imu = rigid_from(imu, "R", "T");
  Eigen::Matrix4d R0 = Eigen::Matrix4d::Identity();
  R0.topLeftCorner<3, 3>() = c.R_rect_00;
  for (size_t n = 0; n < 2; ++n) {
    const std::string suffix = n == 0 ? "02" : "03";
    const auto p = cam.numbers("P_rect_" + suffix, 12);
    for (int i = 0; i < 12; ++i) c.P_rect[n](i / 4, i % 4) = p[i];
    c.K[n] = c.P_rect[n].leftCols<3>();
    const auto& K = c.K[n];
    TRIG_CHECK(K(0, 0) > 0 && K(1, 1) > 0 && K(1, 0) == 0 && K(2, 0) == 0 && K(2, 1) == 0 && K(2, 2) == 1, cam.file(),
               "P_rect_" + suffix, "the left 3x3 block is not a pinhole matrix [[fx,s,cx],[0,fy,cy],[0,0,1]]");
    const auto s = cam.numbers("S_rect_" + suffix, 2);
    TRIG_CHECK(s[0] >= 1 && s[1] >= 1 && s[0] == std::floor(s[0]) && s[1] == std::floor(s[1]), cam.file(),
               "S_rect_" + suffix, "expected a positive integer width and height");
    TRIG_CHECK(s[0] <= io::kMaxImagePixels && s[1] <= io::kMaxImagePixels, cam.file(), "S_rect_" + suffix, "image size ",
               s[0], "x", s[1], " is more than the ", io::kMaxImagePixels, " pixels accepted (2^25)");
    io::check_image_size(static_cast<int64_t>(s[0]), static_cast<int64_t>(s[1]), cam.file(), "S_rect_" + suffix);
    c.width[n] = static_cast<int64_t>(s[0]);
    c.height[n] = static_cast<int64_t>(s[1]);
    // P = K·[I | b] with b the position of rectified camera 0's origin in camera N: b = K⁻¹·P[:,3].
    Eigen::Matrix4d cam_from_rect0 = Eigen::Matrix4d::Identity();
    cam_from_rect0.topRightCorner<3, 1>() = K.inverse() * c.P_rect[n].col(3);
    c.cam_from_velo[n] = cam_from_rect0 * R0 * c.cam0_from_velo;
    c.cam_from_imu[n] = c.cam_from_velo[n] * c.velo_from_imu;
  }
  return c;
}

OxtsPacket read_oxts_packet(const fs::path& path) {
  const std::string file = path.string();
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(path, ec), file, "", "OXTS record not found");
  std::string text = io::read_file(path);
  const auto nl = text.find_first_of("\r\n");
  const std::string rest = nl == std::string::npos ? "" : text.substr(nl);
  TRIG_CHECK(rest.find_first_not_of(" \t\r\n") == std::string::npos, file, "line 2",
             "expected one line of 30 values, found more lines");
  std::vector<double> v;
  std::string bad;
  TRIG_CHECK(parse_numbers(text, v, bad), file, "", "'", bad, "' is not a number");
  TRIG_CHECK(v.size() == 30, file, "", "expected 30 values (lat lon alt roll pitch yaw ... orimode), got ", v.size());
  OxtsPacket p;
  std::copy(v.begin(), v.end(), p.values.begin());
  TRIG_CHECK(std::abs(p.lat()) <= 90 && std::abs(p.lon()) <= 180, file, "lat", "latitude/longitude out of range: ",
             p.lat(), ", ", p.lon());
  return p;
}

Eigen::Matrix4d oxts_mercator_pose(const OxtsPacket& p, double scale) {
  constexpr double er = 6378137.0;
  const double tx = scale * p.lon() * M_PI * er / 180.0;
  const double ty = scale * er * std::log(std::tan((90.0 + p.lat()) * M_PI / 360.0));
  const double rx = p.roll(), ry = p.pitch(), rz = p.yaw();
  Eigen::Matrix3d Rx, Ry, Rz;
  Rx << 1, 0, 0, 0, std::cos(rx), -std::sin(rx), 0, std::sin(rx), std::cos(rx);
  Ry << std::cos(ry), 0, std::sin(ry), 0, 1, 0, -std::sin(ry), 0, std::cos(ry);
  Rz << std::cos(rz), -std::sin(rz), 0, std::sin(rz), std::cos(rz), 0, 0, 0, 1;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Rz * Ry * Rx;
  T.topRightCorner<3, 1>() = Eigen::Vector3d(tx, ty, p.alt());
  return T;
}

std::vector<Eigen::Matrix4d> oxts_poses(const std::vector<OxtsPacket>& packets) {
  std::vector<Eigen::Matrix4d> out;
  if (packets.empty()) return out;
  const double scale = std::cos(packets[0].lat() * M_PI / 180.0);
  const Eigen::Matrix4d first_inv = geometry::invert_rigid(oxts_mercator_pose(packets[0], scale));
  for (const auto& p : packets) out.push_back(first_inv * oxts_mercator_pose(p, scale));
  return out;
}

std::vector<int64_t> read_kitti_timestamps(const fs::path& path) {
  const std::string file = path.string();
  std::error_code ec;
  TRIG_CHECK(fs::is_regular_file(path, ec), file, "", "timestamps file not found");
  std::istringstream in(io::read_file(path));
  std::vector<int64_t> out;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::string where = "line " + std::to_string(number);
    std::tm tm{};
    int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0, consumed = 0;
    char frac[16] = {0};
    const int got = std::sscanf(line.c_str(), "%4d-%2d-%2d %2d:%2d:%2d.%15[0-9]%n", &year, &month, &day, &hour, &minute,
                                &second, frac, &consumed);
    TRIG_CHECK(got == 7 && consumed == static_cast<int>(line.size()) && month >= 1 && month <= 12 && day >= 1 &&
                   day <= 31 && hour < 24 && minute < 60 && second < 61,
               file, where, "expected 'YYYY-MM-DD HH:MM:SS.fraction', got '", line.substr(0, 40), "'");
    tm.tm_year = year - 1900;
    tm.tm_mon = month - 1;
    tm.tm_mday = day;
    tm.tm_hour = hour;
    tm.tm_min = minute;
    tm.tm_sec = second;
    const int64_t seconds = static_cast<int64_t>(timegm(&tm));
    std::string f = std::string(frac) + "000000";
    const int64_t micros = std::stoll(f.substr(0, 6));
    out.push_back(seconds * 1000000 + micros);
  }
  TRIG_CHECK(!out.empty(), file, "", "no timestamps");
  return out;
}

at::Tensor read_kitti_velodyne(const fs::path& path) {
  StageTimer timer(Stage::kRead);
  static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the LiDAR readers assume a little-endian host");
  const std::string file = path.string();
  const io::MappedFile map(path);
  TRIG_CHECK(map.size() > 0, file, "", "empty velodyne file");
  TRIG_CHECK(map.size() % 16 == 0, file, "", "size ", map.size(),
             " bytes is not a multiple of 16 (4 float32 per point: x y z reflectance); truncated?");
  const int64_t n = static_cast<int64_t>(map.size() / 16);
  auto out = at::empty({n, 4}, at::kFloat);
  std::memcpy(out.data_ptr<float>(), map.data(), map.size());
  return out;
}

at::Tensor kitti_velodyne_depth(const fs::path& bin, const KittiCalibration& calib, size_t camera) {
  TORCH_CHECK(camera < 2, "kitti_velodyne_depth: camera must be 0 (image_02) or 1 (image_03)");
  const auto points = read_kitti_velodyne(bin);
  const auto in_cam = transform_points(calib.cam_from_velo[camera], points.narrow(1, 0, 3));
  return depth_from_points(in_cam, calib.K[camera], calib.width[camera], calib.height[camera]);
}

// ---- scenes --------------------------------------------------------------------------------------

at::Tensor KittiScene::image(size_t frame, size_t camera) const {
  const auto& path = frames_.at(frame).images.at(camera);
  auto img = io::read_image_rgb(path);
  const auto& cam = info_.cameras.at(camera);
  TRIG_CHECK(img.size(1) == cam.height && img.size(2) == cam.width, path.string(), "", "image is ", img.size(2), "x",
             img.size(1), " but S_rect of ", cam.name, " is ", cam.width, "x", cam.height);
  return img;
}

at::Tensor KittiScene::depth(size_t frame, size_t camera) const {
  const auto& f = frames_.at(frame);
  const auto& cam = info_.cameras.at(camera);
  if (!f.official.at(camera)) return kitti_velodyne_depth(f.depth[camera], calib_, camera);
  auto d = io::read_depth_png(f.depth[camera]);
  TRIG_CHECK(d.size(0) == cam.height && d.size(1) == cam.width, f.depth[camera].string(), "", "depth map is ", d.size(1),
             "x", d.size(0), " but S_rect of ", cam.name, " is ", cam.width, "x", cam.height);
  return d;
}

at::Tensor KittiScene::image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced) const {
  const auto& cam = info_.cameras.at(camera);
  return io::read_image_rgb_resized(frames_.at(frame).images.at(camera), cam.width, cam.height, width, height, reduced);
}

at::Tensor KittiScene::depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const {
  const auto& f = frames_.at(frame);
  if (f.official.at(camera)) return resize_depth_nearest_valid(depth(frame, camera), height, width);
  return depth_from_points(read_kitti_velodyne(f.depth[camera]), calib_.cam_from_velo[camera], calib_.K[camera],
                           calib_.width[camera], calib_.height[camera], width, height);
}

const fs::path& KittiScene::depth_source(size_t frame, size_t camera) const { return frames_.at(frame).depth.at(camera); }

bool KittiScene::has_official_depth(size_t frame, size_t camera) const { return frames_.at(frame).official.at(camera); }

std::vector<std::shared_ptr<KittiScene>> open_kitti(const ReaderOptions& options) {
  const fs::path root = options.root;
  std::error_code ec;
  TRIG_CHECK(!options.root.empty() && fs::is_directory(root, ec), options.root, "root",
             "not a folder (expected the KITTI raw folder holding <date>/<date>_drive_NNNN_sync/)");
  ExtraOptions extra(options, "kitti");
  const fs::path depth_root = extra.get_string("depth_root", "");
  const std::string depth_mode = extra.get_string("depth", "auto");
  TRIG_CHECK(depth_mode == "auto" || depth_mode == "groundtruth" || depth_mode == "velodyne", options.root, "depth",
             "must be auto, groundtruth or velodyne, got '", depth_mode, "'");
  TRIG_CHECK(depth_mode != "groundtruth" || !depth_root.empty(), options.root, "depth",
             "depth=groundtruth needs the depth_root option");
  if (!depth_root.empty()) {
    TRIG_CHECK(fs::is_directory(depth_root, ec), depth_root.string(), "depth_root", "not a folder");
  }
  const int64_t step = extra.get_int("frame_step", 5);
  const int64_t edge = extra.get_int("edge_frames", 5);
  TRIG_CHECK(step >= 1, options.root, "frame_step", "must be >= 1, got ", step);
  TRIG_CHECK(edge >= 0, options.root, "edge_frames", "must be >= 0, got ", edge);
  std::vector<int64_t> explicit_frames;
  {
    std::stringstream ss(extra.get_string("frames", ""));
    for (std::string item; std::getline(ss, item, ',');) {
      if (item.find_first_not_of(" ") == std::string::npos) continue;
      char* end = nullptr;
      const long long v = std::strtoll(item.c_str(), &end, 10);
      TRIG_CHECK(*end == '\0' && v >= 0, options.root, "frames", "expected comma-separated frame numbers, got '", item,
                 "'");
      explicit_frames.push_back(v);
    }
  }
  const bool check_files = extra.get_bool("check_files", true);
  const SceneSelection selection = SceneSelection::parse(options, extra, "kitti");
  extra.finish();

  // Drives: <root>/<date>/<date>_drive_NNNN_sync.
  const std::regex date_re(R"(\d{4}_\d{2}_\d{2})");
  std::map<std::string, fs::path> drives;
  for (auto it = fs::directory_iterator(root, ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    const std::string date = it->path().filename().string();
    if (!it->is_directory(ec) || !std::regex_match(date, date_re)) continue;
    const std::regex drive_re(date + R"(_drive_\d{4}_sync)");
    std::error_code ec2;
    for (auto d = fs::directory_iterator(it->path(), ec2); !ec2 && d != fs::directory_iterator(); d.increment(ec2)) {
      const std::string name = d->path().filename().string();
      if (d->is_directory(ec2) && std::regex_match(name, drive_re)) drives[name] = d->path();
    }
  }
  TRIG_CHECK(!drives.empty(), options.root, "", "no <date>/<date>_drive_NNNN_sync folders found");
  std::vector<std::string> available;
  for (const auto& [name, path] : drives) available.push_back(name);
  const auto chosen = selection.select(available);

  std::map<std::string, KittiCalibration> calibrations;
  std::vector<std::shared_ptr<KittiScene>> out;
  size_t skipped_frames = 0;
  for (const auto& name : chosen) {
    const fs::path dir = drives.at(name);
    const std::string date = dir.parent_path().filename().string();
    if (calibrations.count(date) == 0) calibrations[date] = read_kitti_calibration(dir.parent_path());
    auto scene = std::shared_ptr<KittiScene>(new KittiScene());
    scene->calib_ = calibrations.at(date);
    scene->info_.dataset = "kitti";
    scene->info_.scene = name;
    for (size_t c = 0; c < 2; ++c) {
      CameraInfo cam;
      cam.name = kitti_camera_names()[c];
      cam.width = scene->calib_.width[c];
      cam.height = scene->calib_.height[c];
      cam.K = scene->calib_.K[c];
      cam.ego_from_cam = scene->calib_.cam_from_imu[c].inverse();
      scene->info_.cameras.push_back(cam);
    }
    const auto timestamps = read_kitti_timestamps(dir / "image_02" / "timestamps.txt");
    const int64_t count = static_cast<int64_t>(timestamps.size());
    std::vector<int64_t> numbers = explicit_frames;
    if (numbers.empty()) {
      for (int64_t f = edge; f < count - edge; f += step) numbers.push_back(f);
    }
    // Official depth: the drive's folder under depth_root/train or depth_root/val.
    fs::path gt_dir;
    if (!depth_root.empty() && depth_mode != "velodyne") {
      for (const char* split : {"train", "val"}) {
        const fs::path p = depth_root / split / name / "proj_depth" / "groundtruth";
        if (fs::is_directory(p, ec)) gt_dir = p;
      }
    }
    // Frame 0 defines the OXTS origin and Mercator scale (convertOxtsToPose).
    const fs::path oxts_dir = dir / "oxts" / "data";
    OxtsPacket first;
    try {
      first = read_oxts_packet(oxts_dir / frame_file(0, "txt"));
    } catch (const Error& e) {
      if (!selection.skip_missing) throw;
      spdlog::warn("kitti reader: skipping drive {}: its first OXTS record (the pose origin) is unusable: {}", name,
                   e.what());
      continue;
    }
    const double scale = std::cos(first.lat() * M_PI / 180.0);
    const Eigen::Matrix4d origin_inv = geometry::invert_rigid(oxts_mercator_pose(first, scale));
    size_t skipped_here = 0;
    std::string first_skip;
    for (const int64_t number : numbers) {
      try {
        TRIG_CHECK(number < count, (dir / "image_02" / "timestamps.txt").string(), "frames", "frame ", number,
                   " is beyond the drive's ", count, " frames");
        KittiScene::Frame f;
        f.number = number;
        FrameInfo info;
        info.timestamp_us = timestamps[static_cast<size_t>(number)];
        info.world_from_ego = origin_inv * oxts_mercator_pose(read_oxts_packet(oxts_dir / frame_file(number, "txt")), scale);
        for (size_t c = 0; c < 2; ++c) {
          const std::string cam = kitti_camera_names()[c];
          f.images[c] = dir / cam / "data" / frame_file(number, "png");
          TRIG_CHECK(!check_files || fs::is_regular_file(f.images[c], ec), f.images[c].string(), "", "image not found");
          const fs::path gt = gt_dir.empty() ? fs::path() : gt_dir / cam / frame_file(number, "png");
          if (!gt.empty() && fs::is_regular_file(gt, ec)) {
            f.depth[c] = gt;
            f.official[c] = true;
          } else {
            TRIG_CHECK(depth_mode != "groundtruth", gt.empty() ? (depth_root / "{train,val}" / name).string() : gt.string(),
                       "", "official depth map not found (depth=groundtruth)");
            f.depth[c] = dir / "velodyne_points" / "data" / frame_file(number, "bin");
            TRIG_CHECK(!check_files || fs::is_regular_file(f.depth[c], ec), f.depth[c].string(), "",
                       "velodyne scan not found (and no official depth map)");
          }
          info.images.push_back(f.images[c].string());
          info.depth.push_back(f.depth[c].string());
        }
        if (!scene->info_.frames.empty()) {
          TRIG_CHECK(info.timestamp_us > scene->info_.frames.back().timestamp_us,
                     (dir / "image_02" / "timestamps.txt").string(), "line " + std::to_string(number + 1),
                     "timestamps must increase with the frame number (frame ", number, ")");
        }
        scene->info_.frames.push_back(std::move(info));
        scene->frames_.push_back(std::move(f));
      } catch (const Error& e) {
        if (!selection.skip_missing) throw;
        if (skipped_here++ == 0) first_skip = e.what();
      }
    }
    if (skipped_here > 0) {
      spdlog::warn("kitti reader: skipping {} of {} frame(s) of {} (on_missing=skip); first: {}", skipped_here,
                   numbers.size(), name, first_skip);
      skipped_frames += skipped_here;
    }
    if (scene->frames_.empty()) {
      TRIG_CHECK(selection.skip_missing, dir.string(), "frames", "no frames selected");
      spdlog::warn("kitti reader: skipping drive {}: no usable frames", name);
      continue;
    }
    out.push_back(std::move(scene));
  }
  if (skipped_frames > 0) spdlog::warn("kitti reader: skipped {} frame(s) in total (on_missing=skip)", skipped_frames);
  TRIG_CHECK(!out.empty(), options.root, "split", "no KITTI drives selected");
  return out;
}

void register_kitti_reader() {
  register_reader("kitti", [](const ReaderOptions& o) {
    const auto scenes = open_kitti(o);
    return std::vector<ScenePtr>(scenes.begin(), scenes.end());
  });
}

}  // namespace trig::data
