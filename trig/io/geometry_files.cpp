#include "trig/io/geometry_files.h"

#include <Eigen/Geometry>

#include <cmath>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "trig/core/error.h"
#include "trig/io/file.h"

namespace trig::io {
namespace {

std::vector<std::string> lines_of(const std::filesystem::path& path) {
  std::istringstream in(read_file(path));
  std::vector<std::string> out;
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

std::vector<double> numbers(const std::string& line, const std::filesystem::path& path, size_t lineno, size_t count,
                            size_t skip = 0) {
  std::istringstream in(line);
  std::string token;
  for (size_t i = 0; i < skip; ++i) in >> token;
  std::vector<double> out;
  double v;
  while (out.size() < count && in >> v) out.push_back(v);
  TRIG_CHECK(out.size() == count, path.string(), "line " + std::to_string(lineno), "expected ", count,
             " numbers, got ", out.size());
  for (double x : out) TRIG_CHECK(std::isfinite(x), path.string(), "line " + std::to_string(lineno), "non-finite number");
  return out;
}

// An id or size read as a number: a whole number within ±2^53 (beyond, double has no integers).
int64_t whole_number(double v, const std::filesystem::path& path, size_t lineno, const char* what) {
  TRIG_CHECK(std::abs(v) <= 9007199254740992.0 && v == std::floor(v), path.string(), "line " + std::to_string(lineno),
             what, " must be a whole number within ±2^53, got ", v);
  return static_cast<int64_t>(v);
}

Eigen::Matrix4d pose_from(const Eigen::Quaterniond& q, const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = q.normalized().toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

}  // namespace

void write_ply(const std::filesystem::path& path, const at::Tensor& points, const at::Tensor& colors) {
  TRIG_CHECK(points.dim() == 2 && points.size(1) == 3, path.string(), "points", "expected [N,3], got ", points.sizes());
  const auto p = points.to(at::kCPU, at::kFloat).contiguous();
  at::Tensor c = colors.defined() ? colors.to(at::kCPU, at::kByte).contiguous()
                                  : at::full({p.size(0), 3}, 200, at::TensorOptions().dtype(at::kByte));
  TRIG_CHECK(c.sizes() == p.sizes(), path.string(), "colors", "expected [N,3] like the points, got ", c.sizes());
  const int64_t n = p.size(0);
  std::string out = "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(n) +
                    "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
                    "property uchar blue\nend_header\n";
  const size_t header = out.size();
  out.resize(header + n * 15);
  const float* pp = p.data_ptr<float>();
  const uint8_t* cp = c.data_ptr<uint8_t>();
  for (int64_t i = 0; i < n; ++i) {
    std::memcpy(&out[header + i * 15], pp + 3 * i, 12);
    std::memcpy(&out[header + i * 15 + 12], cp + 3 * i, 3);
  }
  write_file_atomic(path, out);
}

PointCloud read_ply(const std::filesystem::path& path) {
  const std::string data = read_file(path);
  const std::string end = "end_header\n";
  const size_t header_end = data.find(end);
  TRIG_CHECK(data.rfind("ply\n", 0) == 0 && header_end != std::string::npos, path.string(), "header",
             "not a PLY file (missing 'ply' or 'end_header')");
  std::istringstream header(data.substr(0, header_end));
  int64_t n = -1;
  std::vector<std::string> props;
  bool binary = false;
  for (std::string line; std::getline(header, line);) {
    std::istringstream ls(line);
    std::string word;
    ls >> word;
    if (word == "format") {
      std::string fmt;
      ls >> fmt;
      binary = fmt == "binary_little_endian";
    } else if (word == "element") {
      std::string what;
      ls >> what >> n;
    } else if (word == "property") {
      std::string type, name;
      ls >> type >> name;
      props.push_back(type + " " + name);
    }
  }
  const std::vector<std::string> expected = {"float x", "float y", "float z", "uchar red", "uchar green", "uchar blue"};
  TRIG_CHECK(binary && n >= 0 && props == expected, path.string(), "header",
             "only binary little-endian PLY with float x y z + uchar red green blue is supported");
  const size_t body = header_end + end.size();
  // Compared by division: n · 15 can wrap for a crafted n.
  TRIG_CHECK((data.size() - body) % 15 == 0 && (data.size() - body) / 15 == static_cast<size_t>(n), path.string(), "vertex",
             "the header declares ", n, " vertices but the file holds ", (data.size() - body) / 15.0);
  PointCloud pc;
  pc.points = at::empty({n, 3}, at::kFloat);
  pc.colors = at::empty({n, 3}, at::kByte);
  for (int64_t i = 0; i < n; ++i) {
    std::memcpy(pc.points.data_ptr<float>() + 3 * i, data.data() + body + i * 15, 12);
    std::memcpy(pc.colors.data_ptr<uint8_t>() + 3 * i, data.data() + body + i * 15 + 12, 3);
  }
  return pc;
}

std::string tum_header() { return "# timestamp tx ty tz qx qy qz qw (world_from_cam)\n"; }

std::string tum_line(const TimedPose& p) {
  std::ostringstream os;
  os << std::setprecision(17);
  const Eigen::Quaterniond q(Eigen::Matrix3d(p.world_from_cam.topLeftCorner<3, 3>()));
  const Eigen::Vector3d t = p.world_from_cam.topRightCorner<3, 1>();
  os << p.timestamp_s << " " << t.x() << " " << t.y() << " " << t.z() << " " << q.x() << " " << q.y() << " " << q.z()
     << " " << q.w() << "\n";
  return os.str();
}

void write_tum_trajectory(const std::filesystem::path& path, const std::vector<TimedPose>& poses) {
  std::string out = tum_header();
  for (const auto& p : poses) out += tum_line(p);
  write_file_atomic(path, out);
}

std::vector<TimedPose> read_tum_trajectory(const std::filesystem::path& path) {
  std::vector<TimedPose> out;
  const auto lines = lines_of(path);
  for (size_t i = 0; i < lines.size(); ++i) {
    if (lines[i].empty() || lines[i][0] == '#') continue;
    const auto v = numbers(lines[i], path, i + 1, 8);
    out.push_back({v[0], pose_from(Eigen::Quaterniond(v[7], v[4], v[5], v[6]), Eigen::Vector3d(v[1], v[2], v[3]))});
  }
  return out;
}

void write_colmap_text(const std::filesystem::path& dir, const ColmapModel& model) {
  std::filesystem::create_directories(dir);
  std::ostringstream cams, imgs, pts;
  cams << "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
       << "# Number of cameras: " << model.cameras.size() << "\n"
       << std::setprecision(17);
  for (const auto& c : model.cameras) {
    cams << c.id << " PINHOLE " << c.width << " " << c.height << " " << c.fx << " " << c.fy << " " << c.cx << " " << c.cy
         << "\n";
  }
  imgs << "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
       << "#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: " << model.images.size() << "\n"
       << std::setprecision(17);
  for (const auto& im : model.images) {
    const Eigen::Quaterniond q(Eigen::Matrix3d(im.cam_from_world.topLeftCorner<3, 3>()));
    const Eigen::Vector3d t = im.cam_from_world.topRightCorner<3, 1>();
    imgs << im.id << " " << q.w() << " " << q.x() << " " << q.y() << " " << q.z() << " " << t.x() << " " << t.y() << " "
         << t.z() << " " << im.camera_id << " " << im.name << "\n\n";
  }
  const int64_t n = model.points.defined() ? model.points.size(0) : 0;
  pts << "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n"
      << "# Number of points: " << n << "\n"
      << std::setprecision(9);
  if (n > 0) {
    const auto p = model.points.to(at::kCPU, at::kFloat).contiguous();
    const auto c = model.colors.defined() ? model.colors.to(at::kCPU, at::kByte).contiguous()
                                          : at::full({n, 3}, 200, at::TensorOptions().dtype(at::kByte));
    const float* pp = p.data_ptr<float>();
    const uint8_t* cp = c.data_ptr<uint8_t>();
    for (int64_t i = 0; i < n; ++i) {
      pts << i + 1 << " " << pp[3 * i] << " " << pp[3 * i + 1] << " " << pp[3 * i + 2] << " " << int(cp[3 * i]) << " "
          << int(cp[3 * i + 1]) << " " << int(cp[3 * i + 2]) << " 0\n";
    }
  }
  write_file_atomic(dir / "cameras.txt", cams.str());
  write_file_atomic(dir / "images.txt", imgs.str());
  write_file_atomic(dir / "points3D.txt", pts.str());
}

ColmapModel read_colmap_text(const std::filesystem::path& dir) {
  ColmapModel m;
  const auto cam_path = dir / "cameras.txt";
  const auto cam_lines = lines_of(cam_path);
  for (size_t i = 0; i < cam_lines.size(); ++i) {
    if (cam_lines[i].empty() || cam_lines[i][0] == '#') continue;
    std::istringstream ls(cam_lines[i]);
    ColmapCamera c;
    std::string model_name;
    ls >> c.id >> model_name;
    TRIG_CHECK(model_name == "PINHOLE", cam_path.string(), "line " + std::to_string(i + 1), "only PINHOLE cameras are read, got '",
               model_name, "'");
    const auto v = numbers(cam_lines[i], cam_path, i + 1, 6, 2);
    c.width = whole_number(v[0], cam_path, i + 1, "width");
    c.height = whole_number(v[1], cam_path, i + 1, "height");
    c.fx = v[2], c.fy = v[3], c.cx = v[4], c.cy = v[5];
    m.cameras.push_back(c);
  }
  const auto img_path = dir / "images.txt";
  const auto img_lines = lines_of(img_path);
  for (size_t i = 0; i < img_lines.size(); ++i) {
    if (img_lines[i].empty() || img_lines[i][0] == '#') continue;
    const auto v = numbers(img_lines[i], img_path, i + 1, 9);
    std::istringstream ls(img_lines[i]);
    std::string tok;
    for (int k = 0; k < 9; ++k) ls >> tok;
    ColmapImage im;
    im.id = whole_number(v[0], img_path, i + 1, "IMAGE_ID");
    im.camera_id = whole_number(v[8], img_path, i + 1, "CAMERA_ID");
    ls >> im.name;
    TRIG_CHECK(!im.name.empty(), img_path.string(), "line " + std::to_string(i + 1), "image line without a name");
    im.cam_from_world = pose_from(Eigen::Quaterniond(v[1], v[2], v[3], v[4]), Eigen::Vector3d(v[5], v[6], v[7]));
    m.images.push_back(im);
    ++i;  // the POINTS2D line that follows each image line
  }
  const auto pts_path = dir / "points3D.txt";
  std::vector<float> p;
  std::vector<uint8_t> c;
  const auto pt_lines = lines_of(pts_path);
  for (size_t i = 0; i < pt_lines.size(); ++i) {
    if (pt_lines[i].empty() || pt_lines[i][0] == '#') continue;
    const auto v = numbers(pt_lines[i], pts_path, i + 1, 8);
    for (int k = 1; k <= 3; ++k) p.push_back(static_cast<float>(v[k]));
    for (int k = 4; k <= 6; ++k) {
      TRIG_CHECK(v[k] >= 0 && v[k] <= 255, pts_path.string(), "line " + std::to_string(i + 1), "colour out of 0..255");
      c.push_back(static_cast<uint8_t>(v[k]));
    }
  }
  const int64_t n = static_cast<int64_t>(p.size() / 3);
  m.points = at::from_blob(p.data(), {n, 3}, at::kFloat).clone();
  m.colors = at::from_blob(c.data(), {n, 3}, at::kByte).clone();
  return m;
}

}  // namespace trig::io
