// Waymo v1 (TFRecord / Frame protobuf) and DDAD (DGP JSON / npz) readers.
// Suites named Data* read the real samples in ../shared/fixtures (label `data`); the others build their
// bytes here (label `unit`).
#include <gtest/gtest.h>

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <thread>

#include <zlib.h>

#include "tests/support/model_view_check.h"
#include "tests/support/shared_data.h"
#include "trig/data/datasets/ddad.h"
#include "trig/data/datasets/waymo.h"
#include "trig/data/transforms.h"
#include "trig/geometry/transform.h"
#include "trig/io/file.h"
#include "trig/io/image.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace trig::data {
namespace {

using test::expect_error;
using test::ScratchDir;
using test::write_bytes;

constexpr const char* kDgp = "fixtures/ddad/dgp/tests/data/dgp/test_scene";
constexpr const char* kScene02 = "scene_02/scene_fe9f29d3bde25d182dcf88caf1011acd8cc13624.json";

// ---- byte builders ---------------------------------------------------------------------------------

// A .npy (version 1 or 2) of raw little-endian data.
std::string npy_bytes(const std::string& descr, const std::string& shape, const std::string& data, int version = 1,
                      const std::string& fortran = "False") {
  std::string dict = "{'descr': '" + descr + "', 'fortran_order': " + fortran + ", 'shape': " + shape + ", }";
  const size_t prefix = version == 1 ? 10 : 12;
  while ((prefix + dict.size() + 1) % 64 != 0) dict += ' ';
  dict += '\n';
  std::string out("\x93NUMPY", 6);
  out += static_cast<char>(version);
  out += '\0';
  const uint32_t n = static_cast<uint32_t>(dict.size());
  for (size_t i = 0; i < (version == 1 ? 2u : 4u); ++i) out += static_cast<char>((n >> (8 * i)) & 0xff);
  return out + dict + data;
}

template <class T>
std::string raw(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

// zlib's CRC-32 (for the ZIP container the test writes).
uint32_t crc32_ieee(const std::string& s) {
  uint32_t c = 0xffffffffu;
  for (unsigned char b : s) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
  }
  return ~c;
}

void put16(std::string& s, uint32_t v) {
  s += static_cast<char>(v & 0xff);
  s += static_cast<char>((v >> 8) & 0xff);
}
void put32(std::string& s, uint32_t v) {
  put16(s, v & 0xffff);
  put16(s, v >> 16);
}

// A ZIP archive of stored (uncompressed) members, as np.savez writes.
std::string zip_bytes(const std::vector<std::pair<std::string, std::string>>& members, bool corrupt_crc = false) {
  std::string out, central;
  for (const auto& [name, data] : members) {
    const uint32_t offset = static_cast<uint32_t>(out.size());
    const uint32_t crc = crc32_ieee(data) ^ (corrupt_crc ? 1u : 0u);
    std::string local;
    put32(local, 0x04034b50);
    put16(local, 20);
    put16(local, 0);
    put16(local, 0);  // stored
    put16(local, 0);
    put16(local, 0x21);
    put32(local, crc);
    put32(local, static_cast<uint32_t>(data.size()));
    put32(local, static_cast<uint32_t>(data.size()));
    put16(local, static_cast<uint32_t>(name.size()));
    put16(local, 0);
    out += local + name + data;
    put32(central, 0x02014b50);
    put16(central, 20);
    put16(central, 20);
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put16(central, 0x21);
    put32(central, crc);
    put32(central, static_cast<uint32_t>(data.size()));
    put32(central, static_cast<uint32_t>(data.size()));
    put16(central, static_cast<uint32_t>(name.size()));
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put32(central, 0);
    put32(central, offset);
    central += name;
  }
  const uint32_t cd_offset = static_cast<uint32_t>(out.size());
  out += central;
  put32(out, 0x06054b50);
  put16(out, 0);
  put16(out, 0);
  put16(out, static_cast<uint32_t>(members.size()));
  put16(out, static_cast<uint32_t>(members.size()));
  put32(out, static_cast<uint32_t>(central.size()));
  put32(out, cd_offset);
  put16(out, 0);
  return out;
}

json load_json(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}
void save_json(const fs::path& p, const json& j) { std::ofstream(p) << j.dump(1); }

// Reader options for type "ddad" (and registers it: each test must run on its own under CTest).
ReaderOptions ddad_reader(const fs::path& root, std::map<std::string, std::string> extra = {}, const std::string& split = "") {
  register_ddad_reader();
  ReaderOptions o;
  o.type = "ddad";
  o.root = root.string();
  o.split = split;
  o.extra = std::move(extra);
  return o;
}

// Measures decode + LiDAR projection + resize to the model input (518 wide) per view, with `threads`
// loader threads (each with one intra-op thread), over `rounds` passes of all views of `scenes`.
// `reference`: through image() + depth() + to_model_input instead of the reader's model_view.
double views_per_second(const std::vector<ScenePtr>& scenes, int threads, int rounds, bool reference = false) {
  struct ViewRef {
    const Scene* scene;
    size_t frame, camera;
  };
  std::vector<ViewRef> views;
  for (int r = 0; r < rounds; ++r) {
    for (const auto& s : scenes) {
      for (size_t f = 0; f < s->info().frames.size(); ++f) {
        for (size_t c = 0; c < s->info().cameras.size(); ++c) views.push_back({s.get(), f, c});
      }
    }
  }
  const int saved = at::get_num_threads();
  at::set_num_threads(1);
  std::atomic<size_t> next{0};
  const auto start = std::chrono::steady_clock::now();
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&] {
      ResizeOptions ro;
      for (size_t i = next++; i < views.size(); i = next++) {
        const auto& v = views[i];
        const auto& cam = v.scene->info().cameras[v.camera];
        ro.height = resized_height(cam.width, cam.height, ro);
        const auto out = reference ? to_model_input(v.scene->image(v.frame, v.camera), v.scene->depth(v.frame, v.camera), cam.K, ro)
                                   : v.scene->model_view(v.frame, v.camera, ro);
        ASSERT_EQ(out.image.size(2), 518);
      }
    });
  }
  for (auto& t : pool) t.join();
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  at::set_num_threads(saved);
  return views.size() / s;
}

}  // namespace

// ==== .npy / .npz ====================================================================================

TEST(Npy, ParsesFloat64AndFloat32) {
  const std::vector<double> d{1.5, -2.0, 3.25, 4, 5, 6};
  const auto a = ddad::parse_npy(npy_bytes("<f8", "(2, 3)", raw(d)), "x.npz", "data.npy");
  ASSERT_EQ(a.scalar_type(), at::kDouble);
  ASSERT_EQ(a.sizes(), (at::IntArrayRef{2, 3}));
  EXPECT_DOUBLE_EQ(a[0][2].item<double>(), 3.25);
  EXPECT_DOUBLE_EQ(a[1][0].item<double>(), 4.0);
  const std::vector<float> f{0.5f, 1.5f, 2.5f, 3.5f};
  const auto b = ddad::parse_npy(npy_bytes("<f4", "(4,)", raw(f), 2), "x.npz", "data.npy");
  ASSERT_EQ(b.scalar_type(), at::kFloat);
  ASSERT_EQ(b.sizes(), (at::IntArrayRef{4}));
  EXPECT_FLOAT_EQ(b[3].item<float>(), 3.5f);
  const auto empty = ddad::parse_npy(npy_bytes("<f8", "(0, 4)", ""), "x.npz", "data.npy");
  EXPECT_EQ(empty.sizes(), (at::IntArrayRef{0, 4}));
}

TEST(Npy, RejectsBadInput) {
  const std::string data = raw(std::vector<double>{1, 2, 3, 4});
  const auto bad = [&](const std::string& bytes, const std::string& word) {
    expect_error([&] { ddad::parse_npy(bytes, "cloud.npz", "data.npy"); }, "cloud.npz", word);
  };
  bad("PK\x03\x04 not npy at all", "bad magic");
  bad(std::string("\x93NUMPX\x01\x00\x10\x00", 10) + std::string(16, ' '), "bad magic");
  std::string v9 = npy_bytes("<f8", "(4,)", data);
  v9[6] = 9;
  bad(v9, "unsupported .npy version 9");
  bad(npy_bytes("<i4", "(4,)", data), "unsupported dtype '<i4'");
  bad(npy_bytes(">f8", "(4,)", data), "unsupported dtype '>f8'");
  bad(npy_bytes("<f8", "(4,)", data, 1, "True"), "Fortran");
  bad(npy_bytes("<f8", "(5,)", data), "truncated data");
  bad(npy_bytes("<f8", "(3,)", data), "trailing bytes");
  bad(npy_bytes("<f8", "(2, x)", data), "malformed .npy header");
  std::string structured = npy_bytes("<f8", "(4,)", data);
  const auto at = structured.find("'<f8'");
  structured.replace(at, 5, "[('x', '<f8')]");
  bad(structured, "structured");
  std::string no_shape = npy_bytes("<f8", "(4,)", data);
  no_shape.replace(no_shape.find("'shape'"), 7, "'shapf'");
  bad(no_shape, "unexpected header key 'shapf'");
  std::string long_header = npy_bytes("<f8", "(4,)", data);
  long_header[8] = '\xff';
  long_header[9] = '\x7f';
  bad(long_header.substr(0, 100), "truncated .npy header");
  bad(std::string("\x93NUMPY\x01", 7), "bad magic");  // too short for a header
}

TEST(Npy, NpzPointsAndZipErrors) {
  ScratchDir dir;
  const std::vector<double> pts{1, 2, 3, 0.5, 4, 5, 6, 0.25};
  const auto good = dir / "good.npz";
  write_bytes(good, zip_bytes({{"data.npy", npy_bytes("<f8", "(2, 4)", raw(pts))}}));
  const auto p = ddad::read_npz_points(good);
  ASSERT_EQ(p.sizes(), (at::IntArrayRef{2, 4}));
  EXPECT_DOUBLE_EQ(p[1][2].item<double>(), 6.0);
  // float32 clouds are widened to float64
  const auto f32 = dir / "f32.npz";
  write_bytes(f32, zip_bytes({{"data.npy", npy_bytes("<f4", "(1, 3)", raw(std::vector<float>{7, 8, 9}))}}));
  EXPECT_EQ(ddad::read_npz_points(f32).scalar_type(), at::kDouble);

  const auto not_zip = dir / "not_zip.npz";
  write_bytes(not_zip, npy_bytes("<f8", "(2, 4)", raw(pts)));
  expect_error([&] { ddad::read_npz_points(not_zip); }, "not_zip.npz", "cannot open as a ZIP");
  const auto other = dir / "other.npz";
  write_bytes(other, zip_bytes({{"points.npy", npy_bytes("<f8", "(2, 4)", raw(pts))}}));
  expect_error([&] { ddad::read_npz_points(other); }, "other.npz", "member not found in the archive (members: points.npy)");
  const auto crc = dir / "crc.npz";
  write_bytes(crc, zip_bytes({{"data.npy", npy_bytes("<f8", "(2, 4)", raw(pts))}}, /*corrupt_crc=*/true));
  expect_error([&] { ddad::read_npz_points(crc); }, "crc.npz", "data.npy");
  const auto truncated = dir / "truncated.npz";
  const std::string z = zip_bytes({{"data.npy", npy_bytes("<f8", "(2, 4)", raw(pts))}});
  write_bytes(truncated, z.substr(0, z.size() / 2));
  expect_error([&] { ddad::read_npz_points(truncated); }, "truncated.npz", "ZIP");
  const auto short_data = dir / "short.npz";
  write_bytes(short_data, zip_bytes({{"data.npy", npy_bytes("<f8", "(3, 4)", raw(pts))}}));
  expect_error([&] { ddad::read_npz_points(short_data); }, "short.npz", "truncated data");
  const auto flat = dir / "flat.npz";
  write_bytes(flat, zip_bytes({{"data.npy", npy_bytes("<f8", "(8,)", raw(pts))}}));
  expect_error([&] { ddad::read_npz_points(flat); }, "flat.npz", "expected a point array");
  const auto bad_magic = dir / "magic.npz";
  write_bytes(bad_magic, zip_bytes({{"data.npy", "garbage bytes, not an array"}}));
  expect_error([&] { ddad::read_npz_points(bad_magic); }, "magic.npz", "bad magic");
  expect_error([&] { ddad::read_npz_points(dir / "absent.npz"); }, "absent.npz", "not found");
}

// ==== DDAD: unit ===================================================================================

TEST(Ddad, Timestamps) {
  EXPECT_EQ(ddad::parse_timestamp_us("1970-01-01T00:00:00Z", "f", "t"), 0);
  EXPECT_EQ(ddad::parse_timestamp_us("2000-03-01T12:30:05.5Z", "f", "t"), 951913805500000);
  // the fixture's obfuscated year 2464 equals the µs in its file names
  EXPECT_EQ(ddad::parse_timestamp_us("2464-11-12T01:04:10.027900Z", "f", "t"), 15616458250027900);
  EXPECT_EQ(ddad::parse_timestamp_us("2464-11-12T01:04:10.027900123Z", "f", "t"), 15616458250027900);
  for (const char* bad : {"", "2464-11-12", "2464-11-12T01:04:10", "2464-13-12T01:04:10Z", "2464-11-12T01:04:10.Z",
                          "2464-11-12T01:04:10+01:00", "24x4-11-12T01:04:10Z"}) {
    expect_error([&] { ddad::parse_timestamp_us(bad, "scene.json", "samples[0].id.timestamp"); }, "scene.json",
                 "RFC-3339");
  }
}

TEST(Ddad, Options) {
  ReaderOptions o;
  o.root = "/data/ddad";
  EXPECT_EQ(ddad::parse_options(o).cameras.size(), 6u);
  EXPECT_EQ(ddad::parse_options(o).frame_step, 5);
  o.extra = {{"frame_step", "1"}, {"cameras", "CAMERA_01, camera_05"}, {"missing_cameras", "skip_scene"}};
  const auto p = ddad::parse_options(o);
  EXPECT_EQ(p.frame_step, 1);
  EXPECT_EQ(p.cameras, (std::vector<std::string>{"CAMERA_01", "camera_05"}));
  EXPECT_TRUE(p.skip_incomplete_scenes);
  o.extra = {{"frame_stpe", "1"}};
  expect_error([&] { ddad::parse_options(o); }, "/data/ddad", "unknown option");
  o.extra = {{"frame_step", "0"}};
  expect_error([&] { ddad::parse_options(o); }, "/data/ddad", "positive integer");
  o.extra = {{"frame_step", "2x"}};
  expect_error([&] { ddad::parse_options(o); }, "/data/ddad", "positive integer");
  o.extra = {{"cameras", "CAMERA_01,camera_01"}};
  expect_error([&] { ddad::parse_options(o); }, "/data/ddad", "listed twice");
  o.extra = {{"missing_cameras", "ignore"}};
  expect_error([&] { ddad::parse_options(o); }, "/data/ddad", "skip_scene");
}

TEST(Ddad, UndistortKeepsKAndInvertsTheModel) {
  // A point seen at distorted pixel (ud, vd) lands at its pinhole position K·(x, y, 1) after undistortion.
  Eigen::Matrix3d K;
  K << 100, 0, 80, 0, 100, 60, 0, 0, 1;
  const std::vector<double> coeffs{-0.2, 0.05, 0.001, -0.002, 0.0};
  const int64_t w = 160, h = 120;
  // Distorted image: one bright pixel where the ray (x, y) = (0.4, 0.3) lands after distortion.
  const double x = 0.4, y = 0.3, r2 = x * x + y * y;
  const double radial = 1 + coeffs[0] * r2 + coeffs[1] * r2 * r2;
  const double xd = x * radial + 2 * coeffs[2] * x * y + coeffs[3] * (r2 + 2 * x * x);
  const double yd = y * radial + coeffs[2] * (r2 + 2 * y * y) + 2 * coeffs[3] * x * y;
  const int ud = static_cast<int>(std::lround(100 * xd + 80)), vd = static_cast<int>(std::lround(100 * yd + 60));
  auto img = at::zeros({3, h, w});
  img.select(1, vd).select(1, ud).fill_(1.0);
  const auto out = undistort_image(img, K, coeffs);
  ASSERT_EQ(out.sizes(), img.sizes());
  const auto flat = out[0].argmax().item<int64_t>();
  EXPECT_NEAR(flat % w, 100 * x + 80, 1.01);
  EXPECT_NEAR(flat / w, 100 * y + 60, 1.01);
  // zero coefficients leave the image as it is
  EXPECT_TRUE(at::equal(undistort_image(img, K, {0, 0, 0, 0}), img));
}

// ==== DDAD: the DGP fixture ==========================================================================

TEST(DataDdad, Scene02CamerasCalibrationAndPoses) {
  TRIG_REQUIRE_SHARED(root, kDgp);
  ddad::Options o;
  o.frame_step = 1;
  const auto scene = ddad::open_scene(root / kScene02, o);
  const auto& info = scene->info();
  EXPECT_EQ(info.dataset, "ddad");
  EXPECT_EQ(info.scene, "scene_02");
  ASSERT_EQ(info.cameras.size(), 6u);
  ASSERT_EQ(info.frames.size(), 3u);
  const std::vector<std::string> order{"CAMERA_01", "CAMERA_05", "CAMERA_06", "CAMERA_07", "CAMERA_08", "CAMERA_09"};
  const auto calib = load_json(root / "scene_02/calibration/64b9fde6360457d8beddcfb06c512fec6e2989d8.json");
  for (size_t c = 0; c < 6; ++c) {
    const auto& cam = info.cameras[c];
    EXPECT_EQ(cam.name, order[c]);
    EXPECT_EQ(cam.width, 1936);
    EXPECT_EQ(cam.height, 1216);
    size_t k = 0;
    while (calib["names"][k] != order[c]) ++k;
    const auto& in = calib["intrinsics"][k];
    EXPECT_DOUBLE_EQ(cam.K(0, 0), in["fx"].get<double>());
    EXPECT_DOUBLE_EQ(cam.K(1, 1), in["fy"].get<double>());
    EXPECT_DOUBLE_EQ(cam.K(0, 2), in["cx"].get<double>());
    EXPECT_DOUBLE_EQ(cam.K(1, 2), in["cy"].get<double>());
    EXPECT_EQ(cam.K(2, 2), 1.0);
    const auto& ex = calib["extrinsics"][k];
    EXPECT_NEAR(cam.ego_from_cam(0, 3), ex["translation"]["x"].get<double>(), 1e-12);
    EXPECT_NEAR(cam.ego_from_cam(2, 3), ex["translation"]["z"].get<double>(), 1e-12);
    EXPECT_TRUE(geometry::is_rigid(cam.ego_from_cam));
  }
  EXPECT_DOUBLE_EQ(info.cameras[0].K(0, 0), 2181.530254382263);
  // The optical axis (+z, OpenCV) of CAMERA_01 looks forward (+x of the vehicle), CAMERA_09 backward.
  const Eigen::Vector3d fwd = info.cameras[0].ego_from_cam.block<3, 1>(0, 2);
  EXPECT_GT(fwd.x(), 0.99);
  EXPECT_LT(info.cameras[5].ego_from_cam(0, 2), -0.99);
  // Timestamps are the sample times (= the LiDAR file names, µs).
  EXPECT_EQ(info.frames[0].timestamp_us, 15616458250027900);
  EXPECT_EQ(info.frames[2].timestamp_us, 15616458252028828);
  EXPECT_NE(info.frames[1].images[0].find("rgb/CAMERA_01/15616458250936520.jpg"), std::string::npos);
  ASSERT_EQ(info.frames[0].depth.size(), 6u);
  EXPECT_NE(info.frames[0].depth[0].find("point_cloud/LIDAR/15616458250027900.npz"), std::string::npos);
  // The LiDAR extrinsic is identity, so world_from_ego is the LiDAR datum pose; the vehicle moves ~10 m
  // over the 2 s of the three samples, and stays on a near-level road.
  for (size_t t = 0; t < 3; ++t) EXPECT_TRUE(geometry::is_rigid(info.frames[t].world_from_ego));
  const double moved = (info.frames[2].world_from_ego.block<3, 1>(0, 3) - info.frames[0].world_from_ego.block<3, 1>(0, 3)).norm();
  EXPECT_GT(moved, 1.0);
  EXPECT_LT(moved, 60.0);
  EXPECT_GT(info.frames[0].world_from_ego(2, 2), 0.99);
  EXPECT_NEAR(info.frames[0].world_from_ego(0, 3), 111.45486229951824, 1e-9);
  // Extrinsics are sensor→vehicle: each camera datum's pose · inv(extrinsic) is the same vehicle pose
  // as the LiDAR's, up to the ~0.1 s between their timestamps (reference/datasets.md §4.4).
  const auto scene_json = load_json(root / kScene02);
  int checked = 0;
  for (const auto& d : scene_json["data"]) {
    const std::string name = d["id"]["name"];
    if (d["key"] != scene_json["samples"][0]["datum_keys"][1] || name != "CAMERA_01") continue;
    const auto& p = d["datum"]["image"]["pose"];
    const Eigen::Matrix4d world_from_cam = geometry::rigid_from_quat_wxyz(
        Eigen::Vector4d(p["rotation"]["qw"], p["rotation"]["qx"], p["rotation"]["qy"], p["rotation"]["qz"]),
        Eigen::Vector3d(p["translation"]["x"], p["translation"]["y"], p["translation"]["z"]));
    const Eigen::Matrix4d ego = world_from_cam * geometry::invert_rigid(info.cameras[0].ego_from_cam);
    EXPECT_LT((ego.block<3, 1>(0, 3) - info.frames[0].world_from_ego.block<3, 1>(0, 3)).norm(), 0.2);
    EXPECT_GT((ego.block<3, 3>(0, 0).transpose() * info.frames[0].world_from_ego.block<3, 3>(0, 0)).trace(), 2.999);
    ++checked;
  }
  EXPECT_EQ(checked, 1);
}

TEST(DataDdad, DefaultStepKeepsEveryFifthSample) {
  TRIG_REQUIRE_SHARED(root, kDgp);
  const auto scene = ddad::open_scene(root / kScene02, ddad::Options{});
  ASSERT_EQ(scene->info().frames.size(), 1u);  // samples 0 of 0..2
  EXPECT_EQ(scene->info().frames[0].timestamp_us, 15616458250027900);
  ddad::Options two;
  two.frame_step = 2;
  EXPECT_EQ(ddad::open_scene(root / kScene02, two)->info().frames.size(), 2u);  // samples 0, 2
}

TEST(DataDdad, LidarDepthInCamera01) {
  TRIG_REQUIRE_SHARED(root, kDgp);
  ddad::Options o;
  o.frame_step = 1;
  const auto scene = ddad::open_scene(root / kScene02, o);
  const auto depth = scene->depth(0, 0);
  ASSERT_EQ(depth.sizes(), (at::IntArrayRef{1216, 1936}));
  const auto valid = depth > 0;
  const int64_t n = valid.sum().item<int64_t>();
  // reference/datasets.md §4.6: ~5 157 LiDAR points land in CAMERA_01, median 26 m.
  EXPECT_GT(n, 3000);
  EXPECT_LT(n, 8000);
  const auto values = depth.masked_select(valid);
  EXPECT_GT(values.min().item<float>(), 1.0f);
  EXPECT_LT(values.max().item<float>(), 150.0f);
  const double median = values.median().item<float>();
  EXPECT_GT(median, 15.0);
  EXPECT_LT(median, 40.0);
  // Every camera sees some of the cloud; the rear camera too.
  for (size_t c = 1; c < 6; ++c) EXPECT_GT((scene->depth(0, c) > 0).sum().item<int64_t>(), 500) << c;
  // The image decodes at the declared size.
  const auto img = scene->image(0, 0);
  ASSERT_EQ(img.sizes(), (at::IntArrayRef{3, 1216, 1936}));
  EXPECT_GE(img.min().item<float>(), 0.f);
  EXPECT_LE(img.max().item<float>(), 1.f);
  EXPECT_GT(img.mean().item<float>(), 0.05f);
}

TEST(DataDdad, ReaderSplitsAndMissingCameras) {
  TRIG_REQUIRE_SHARED(root, kDgp);
  register_ddad_reader();
  // scene_01 has only CAMERA_01, 05, 06: the default six cameras are an error naming the first missing one.
  expect_error([&] { open_scenes(ddad_reader(root)); }, "scene_01", "no datum for camera CAMERA_07");
  // ... a configured subset opens both scenes, in the split file's order ...
  const auto both = open_scenes(ddad_reader(root, {{"cameras", "CAMERA_01,CAMERA_05,CAMERA_06"}, {"frame_step", "1"}}, "val"));
  ASSERT_EQ(both.size(), 2u);
  EXPECT_EQ(both[0]->info().scene, "scene_01");
  EXPECT_EQ(both[1]->info().cameras.size(), 3u);
  EXPECT_EQ(both[0]->info().frames.size(), 3u);
  // ... and skip_scene keeps only the complete scene.
  const auto complete = open_scenes(ddad_reader(root, {{"missing_cameras", "skip_scene"}}, "train"));
  ASSERT_EQ(complete.size(), 1u);
  EXPECT_EQ(complete[0]->info().scene, "scene_02");
  // The dataset JSON as root, a split list file, max_scenes.
  ScratchDir dir;
  write_bytes(dir / "list.txt", "# DDAD scenes\nscene_02\n");
  const auto listed = open_scenes(ddad_reader(root / "scene_dataset_v1.0.json", {}, (dir / "list.txt").string()));
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_EQ(listed[0]->info().scene, "scene_02");
  auto limited = ddad_reader(root, {{"cameras", "CAMERA_01"}});
  limited.max_scenes = 1;
  EXPECT_EQ(open_scenes(limited).size(), 1u);
  write_bytes(dir / "bad_list.txt", "scene_03\n");
  expect_error([&] { open_scenes(ddad_reader(root, {}, (dir / "bad_list.txt").string())); }, "bad_list.txt",
               "scene 'scene_03' is not in");
  expect_error([&] { open_scenes(ddad_reader(root, {}, "2")); }, "scene_dataset_v1.0.json", "has no split 2");
  expect_error([&] { open_scenes(ddad_reader(root, {}, "valid")); }, "valid", "neither a split name");
  expect_error([&] { open_scenes(ddad_reader(dir.path())); }, dir.path().string(), "no ddad.json");
}

// A writable copy of scene_02 (JSON files copied, image and LiDAR folders linked).
struct Scene02Copy {
  ScratchDir dir;
  fs::path scene_json, calib_json;
  explicit Scene02Copy(const fs::path& root) {
    const fs::path src = root / "scene_02";
    const fs::path dst = dir / "scene_02";
    fs::create_directories(dst / "calibration");
    fs::copy_file(root / kScene02, dst / fs::path(kScene02).filename());
    fs::copy_file(src / "calibration/64b9fde6360457d8beddcfb06c512fec6e2989d8.json",
                  dst / "calibration/64b9fde6360457d8beddcfb06c512fec6e2989d8.json");
    fs::create_directory_symlink(src / "rgb", dst / "rgb");
    fs::create_directories(dst / "point_cloud");
    fs::copy(src / "point_cloud/LIDAR", dst / "point_cloud/LIDAR");
    scene_json = dst / fs::path(kScene02).filename();
    calib_json = dst / "calibration/64b9fde6360457d8beddcfb06c512fec6e2989d8.json";
  }
};

TEST(DataDdad, BadSceneAndCalibrationJson) {
  TRIG_REQUIRE_SHARED(root, kDgp);
  Scene02Copy copy(root);
  const json scene = load_json(copy.scene_json), calib = load_json(copy.calib_json);
  ddad::Options o;
  o.frame_step = 1;
  EXPECT_EQ(ddad::open_scene(copy.scene_json, o)->info().frames.size(), 3u);
  const auto scene_case = [&](const std::function<void(json&)>& edit, const std::string& word) {
    json j = scene;
    edit(j);
    save_json(copy.scene_json, j);
    expect_error([&] { ddad::open_scene(copy.scene_json, o); }, copy.scene_json.string(), word);
    save_json(copy.scene_json, scene);
  };
  scene_case([](json& j) { j.erase("samples"); }, "samples: required key is missing");
  scene_case([](json& j) { j["data"] = json::object(); }, "data: expected a list");
  scene_case([](json& j) { j["samples"] = json::array(); }, "no samples");
  scene_case([](json& j) { j["samples"][1]["datum_keys"][0] = "0000"; }, "datum key '0000' is not in the scene's data");
  scene_case([](json& j) { j["samples"][0]["datum_keys"][1] = 17; }, "samples[0].datum_keys[1]: expected a string");
  scene_case([](json& j) { j["samples"][2]["id"]["timestamp"] = "yesterday"; }, "samples[2].id.timestamp");
  scene_case([](json& j) { j["samples"][2]["id"]["timestamp"] = "2000-01-01T00:00:00Z"; }, "increasing time order");
  scene_case([](json& j) { j["data"][1]["datum"]["image"]["width"] = "wide"; }, "data[1].datum.image.width: expected an integer");
  scene_case([](json& j) { j["data"][1]["datum"]["image"].erase("filename"); }, "data[1].datum.image.filename: required");
  scene_case([](json& j) { j["data"][1]["datum"]["image"]["filename"] = "rgb/CAMERA_01/none.jpg"; }, "does not exist");
  scene_case([](json& j) { j["data"][1]["datum"]["image"]["pose"]["rotation"]["qw"] = "1"; }, "rotation.qw: expected a number");
  scene_case([](json& j) { j["data"][1]["datum"]["image"]["pose"]["rotation"]["qw"] = 3.0; }, "unit quaternion");
  scene_case([](json& j) { j["data"][1]["datum"]["image"].erase("pose"); }, "data[1].datum.image.pose: required key is missing");
  scene_case([](json& j) { j["data"][0]["datum"]["point_cloud"]["point_format"] = {"Z", "Y", "X"}; }, "must start with X, Y, Z");
  scene_case([](json& j) { j["data"][0]["datum"]["point_cloud"]["filename"] = "point_cloud/LIDAR/a.ply"; }, ".npz");
  scene_case([](json& j) { j["data"][1]["datum"] = {{"point_cloud", json::object()}}; }, "is not an image");
  scene_case([](json& j) { j["data"][2]["key"] = j["data"][1]["key"]; }, "duplicate datum key");
  scene_case([](json& j) { j["data"][3]["datum"]["image"]["height"] = 100; }, "differs from the scene's first frame");
  write_bytes(copy.scene_json, test::read_bytes(root / kScene02).substr(0, 500));
  expect_error([&] { ddad::open_scene(copy.scene_json, o); }, copy.scene_json.string(), "not valid JSON");
  save_json(copy.scene_json, scene);

  const auto calib_case = [&](const std::function<void(json&)>& edit, const std::string& word) {
    json j = calib;
    edit(j);
    save_json(copy.calib_json, j);
    expect_error([&] { ddad::open_scene(copy.scene_json, o); }, copy.calib_json.string(), word);
    save_json(copy.calib_json, calib);
  };
  calib_case([](json& j) { j.erase("names"); }, "names: required key is missing");
  calib_case([](json& j) { j["intrinsics"].erase(0); }, "equal lengths");
  calib_case([](json& j) { j["intrinsics"][1]["fx"] = "2000"; }, "intrinsics[1].fx: expected a number");
  calib_case([](json& j) { j["intrinsics"][1]["fx"] = -5.0; }, "focal lengths must be positive");
  calib_case([](json& j) { j["intrinsics"][2]["fisheye"] = true; }, "fisheye");
  calib_case([](json& j) { j["extrinsics"][3].erase("rotation"); }, "extrinsics[3].rotation: required key is missing");
  calib_case([](json& j) { j["names"][2] = "CAMERA_55"; }, "no calibration for camera CAMERA_05");
  calib_case([](json& j) { j["names"][2] = "camera_01"; }, "duplicate sensor name");

  // Distortion coefficients given: the image is undistorted (it changes) but keeps its size.
  {
    json j = calib;
    j["intrinsics"][1]["k1"] = -0.1;
    save_json(copy.calib_json, j);
    const auto distorted = ddad::open_scene(copy.scene_json, o);
    save_json(copy.calib_json, calib);
    const auto plain = ddad::open_scene(copy.scene_json, o);
    const auto a = distorted->image(0, 0), b = plain->image(0, 0);
    ASSERT_EQ(a.sizes(), b.sizes());
    EXPECT_GT((a - b).abs().mean().item<float>(), 0.01f);
    EXPECT_TRUE(at::equal(plain->image(0, 1), distorted->image(0, 1)));  // other cameras untouched
  }

  // A broken point cloud is an error naming it when its depth is read.
  const auto npz = copy.scene_json.parent_path() / "point_cloud/LIDAR/15616458250027900.npz";
  fs::remove(npz);
  write_bytes(npz, "this is not a zip");
  const auto scene_ok = ddad::open_scene(copy.scene_json, o);
  expect_error([&] { scene_ok->depth(0, 0); }, "15616458250027900.npz", "cannot open as a ZIP");
  EXPECT_TRUE(scene_ok->depth(1, 0).defined());

  // A bad scene-dataset JSON.
  ScratchDir ds;
  write_bytes(ds / "scene_dataset.json", "{\"metadata\": {}}");
  expect_error([&] { open_scenes(ddad_reader(ds.path())); }, "scene_dataset.json", "scene_splits: required key is missing");
  write_bytes(ds / "scene_dataset.json", "{\"scene_splits\": {\"0\": {\"filenames\": [3]}}}");
  expect_error([&] { open_scenes(ddad_reader(ds.path())); }, "scene_dataset.json", "filenames[0]: expected a string");
}

TEST(ModelView, DdadScene02StaysWithinThePixelBound) {
  TRIG_REQUIRE_SHARED(root, kDgp);
  ddad::Options o;
  o.frame_step = 1;
  const auto scene = ddad::open_scene(root / kScene02, o);
  ResizeOptions ro;
  const auto& cam = scene->info().cameras[0];
  ro.height = resized_height(cam.width, cam.height, ro);
  for (size_t c : {0u, 1u}) test::expect_model_view_matches_reference(*scene, 0, c, ro, "ddad " + scene->info().cameras[c].name);
}

TEST(DataDdad, DISABLED_Throughput) {
  TRIG_REQUIRE_SHARED(root, kDgp);
  ddad::Options o;
  o.frame_step = 1;
  const std::vector<ScenePtr> scenes{ddad::open_scene(root / kScene02, o)};
  views_per_second(scenes, 1, 1);  // warm-up (file cache)
  for (const int threads : {1, 2}) {
    std::printf("DDAD: %.2f views/s with %d thread(s) (image() + depth() + to_model_input: %.2f)\n",
                views_per_second(scenes, threads, 2), threads, views_per_second(scenes, threads, 2, true));
  }
}

// ==== Waymo: unit ==================================================================================

namespace {

constexpr const char* kPvps = "fixtures/waymo/waymo-open-dataset/src/waymo_open_dataset/utils/testdata/pvps_data_one_frame.tfrecord";
constexpr const char* kMmdetVal = "fixtures/waymo/mmdetection3d/tests/data/waymo/waymo_format/validation/val.tfrecord";

// A protobuf writer for the tests' messages.
struct Pb {
  std::string s;
  Pb& raw_varint(uint64_t v) {
    do {
      uint8_t b = v & 0x7f;
      v >>= 7;
      if (v) b |= 0x80;
      s += static_cast<char>(b);
    } while (v);
    return *this;
  }
  Pb& tag(int field, int wire) { return raw_varint(static_cast<uint64_t>(field) << 3 | wire); }
  Pb& u(int field, uint64_t v) { return tag(field, 0).raw_varint(v); }
  Pb& d(int field, double v) {
    tag(field, 1);
    s.append(reinterpret_cast<const char*>(&v), 8);
    return *this;
  }
  Pb& f(int field, float v) {
    tag(field, 5);
    s.append(reinterpret_cast<const char*>(&v), 4);
    return *this;
  }
  Pb& bytes(int field, const std::string& b) {
    tag(field, 2).raw_varint(b.size());
    s += b;
    return *this;
  }
  Pb& msg(int field, const Pb& m) { return bytes(field, m.s); }
  Pb& doubles(int field, const std::vector<double>& v, bool packed) {
    if (packed) return bytes(field, raw(v));
    for (double x : v) d(field, x);
    return *this;
  }
};

Pb transform_pb(const Eigen::Matrix4d& m, bool packed = false) {
  std::vector<double> v;
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) v.push_back(m(i, j));
  }
  return Pb().doubles(1, v, packed);
}

std::string zlib_compress(const std::string& in) {
  uLongf n = compressBound(in.size());
  std::string out(n, '\0');
  EXPECT_EQ(compress2(reinterpret_cast<Bytef*>(out.data()), &n, reinterpret_cast<const Bytef*>(in.data()), in.size(), 6), Z_OK);
  out.resize(n);
  return out;
}

std::string matrix_float(const std::vector<int64_t>& shape, const std::vector<float>& data) {
  Pb dims;
  std::string packed;
  for (auto d : shape) packed += Pb().raw_varint(static_cast<uint64_t>(d)).s;
  dims.bytes(1, packed);
  return Pb().bytes(1, raw(data)).msg(2, dims).s;
}

Eigen::Matrix4d pose_of(double yaw, const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

// A small synthetic segment: cameras FRONT (identity rotation) and FRONT_LEFT (yaw 45°), 64×48, f=50;
// the TOP laser with a 2×8 range image holding one first-return point (row 0, col 3, 20 m) and one
// second-return point (row 0, col 3, 10 m).
struct Segment {
  int records = 6;
  bool lidar = true;
  std::string range_image;  // replaces the compressed first-return range image when set
  bool top_pose = true;
  bool drop_front_left_image_in_record5 = false;
  bool drop_pose_in_record5 = false;
  int intrinsic_count = 9;
  bool skewed_extrinsic = false;
  bool change_calibration_in_record5 = false;
  double camera_ahead_m = 0;  // CameraImage.pose = Frame.pose · T(camera_ahead_m, 0, 0)
  std::vector<double> distortion{0, 0, 0, 0, 0};
  std::string jpeg;

  static Eigen::Matrix4d frame_pose(int k) { return pose_of(M_PI / 6, Eigen::Vector3d(100 + k, 200, 5)); }
  static Eigen::Matrix4d front_extrinsic() { return pose_of(0, Eigen::Vector3d(1.5, 0, 2.0)); }
  static Eigen::Matrix4d front_left_extrinsic() { return pose_of(M_PI / 4, Eigen::Vector3d(1.5, 0.5, 2.0)); }
  static Eigen::Matrix4d top_extrinsic() { return pose_of(0, Eigen::Vector3d(0, 0, 2.0)); }

  std::string frame(int k) const {
    Pb context;
    context.bytes(1, "synthetic_segment_0001");
    for (int cam : {1, 2}) {
      Pb cc;
      cc.u(1, cam);
      std::vector<double> intr{50, 50, 32, 24};
      intr.insert(intr.end(), distortion.begin(), distortion.end());
      if (change_calibration_in_record5 && k == 5) intr[0] = 51;
      intr.resize(intrinsic_count, 0.0);
      cc.doubles(2, intr, /*packed=*/cam == 2);  // both encodings
      Eigen::Matrix4d ext = cam == 1 ? front_extrinsic() : front_left_extrinsic();
      if (skewed_extrinsic) ext(0, 1) = 0.3;
      cc.msg(3, transform_pb(ext, cam == 1));
      cc.u(4, 64).u(5, 48).u(6, 2);
      context.msg(2, cc);
    }
    Pb lc;
    lc.u(1, 1).doubles(2, {-0.05, 0.02}, false).msg(5, transform_pb(top_extrinsic()));
    context.msg(3, lc);
    context.msg(4, Pb().bytes(2, "Day"));  // stats: skipped
    Pb fr;
    fr.msg(1, context);
    fr.u(2, 1000000000000000 + k * 100000);
    if (!(drop_pose_in_record5 && k == 5)) fr.msg(3, transform_pb(frame_pose(k)));
    for (int cam : {1, 2}) {
      if (drop_front_left_image_in_record5 && k == 5 && cam == 2) continue;
      Pb im;
      im.u(1, cam).bytes(2, jpeg);
      im.msg(3, transform_pb(frame_pose(k) * pose_of(0, Eigen::Vector3d(camera_ahead_m, 0, 0))));
      im.d(5, 1e9 + k * 0.1);
      im.u(99, 7);  // an unknown field
      fr.msg(4, im);
    }
    if (lidar) {
      std::vector<float> r1(2 * 8 * 4, 0.f), r2(2 * 8 * 4, 0.f);
      r1[(0 * 8 + 3) * 4] = 20.f;
      r1[(1 * 8 + 6) * 4] = -1.f;  // no return
      r2[(0 * 8 + 3) * 4] = 10.f;
      std::vector<float> pose(2 * 8 * 6);
      const Eigen::Matrix4d fp = frame_pose(k);
      for (int p = 0; p < 16; ++p) {
        pose[p * 6 + 2] = static_cast<float>(M_PI / 6);  // yaw; roll = pitch = 0
        pose[p * 6 + 3] = static_cast<float>(fp(0, 3));
        pose[p * 6 + 4] = static_cast<float>(fp(1, 3));
        pose[p * 6 + 5] = static_cast<float>(fp(2, 3));
      }
      Pb ri1;
      ri1.bytes(2, range_image.empty() ? zlib_compress(matrix_float({2, 8, 4}, r1)) : range_image);
      if (top_pose) ri1.bytes(4, zlib_compress(matrix_float({2, 8, 6}, pose)));
      Pb ri2;
      ri2.bytes(2, zlib_compress(matrix_float({2, 8, 4}, r2)));
      fr.msg(5, Pb().u(1, 1).msg(2, ri1).msg(3, ri2));
      fr.msg(5, Pb().u(1, 2));  // FRONT laser without range images
    }
    fr.msg(6, Pb().bytes(1, "a laser label"));  // skipped
    return fr.s;
  }
  std::string bytes() const {
    std::string out;
    for (int k = 0; k < records; ++k) out += waymo::tfrecord_record(frame(k));
    return out;
  }
};

std::string test_jpeg(const ScratchDir& dir) {
  auto img = at::zeros({3, 48, 64});
  img[0] = at::linspace(0, 1, 64).view({1, 64}).expand({48, 64});
  img[1] = at::linspace(0, 1, 48).view({48, 1}).expand({48, 64});
  img[2].fill_(0.5);
  io::write_image(dir / "cam.jpg", img);
  return test::read_bytes(dir / "cam.jpg");
}

fs::path write_segment(const ScratchDir& dir, Segment seg, const std::string& name = "segment.tfrecord") {
  if (seg.jpeg.empty()) seg.jpeg = test_jpeg(dir);
  write_bytes(dir / name, seg.bytes());
  return dir / name;
}

// Expected FRONT pixel and depth of a vehicle-frame point, by hand: Waymo camera axes x forward,
// y left, z up; OpenCV x = −y, y = −z, z = x.
void expect_point_in_front(const at::Tensor& depth, const Eigen::Vector3d& in_vehicle, double ahead) {
  const Eigen::Vector3d c = in_vehicle - Eigen::Vector3d(1.5 + ahead, 0, 2.0);  // FRONT: identity rotation
  const double z = c.x(), u = 50 * (-c.y() / z) + 32, v = 50 * (-c.z() / z) + 24;
  const auto ui = std::lround(u), vi = std::lround(v);
  ASSERT_TRUE(ui >= 0 && ui < 64 && vi >= 0 && vi < 48) << u << ", " << v;
  EXPECT_NEAR(depth[vi][ui].item<float>(), z, 1e-4) << "at pixel " << ui << ", " << vi;
}

Eigen::Vector3d top_point(double range, int row, int col) {
  const double incl = row == 0 ? 0.02 : -0.05;  // beam_inclinations reversed: row 0 = highest
  const double az = ((8 - col - 0.5) / 8 * 2 - 1) * M_PI;
  return Eigen::Vector3d(range * std::cos(incl) * std::cos(az), range * std::cos(incl) * std::sin(az),
                         range * std::sin(incl) + 2.0);
}

}  // namespace

TEST(Crc32c, KnownVectors) {
  EXPECT_EQ(waymo::crc32c("123456789", 9), 0xE3069283u);
  EXPECT_EQ(waymo::crc32c("", 0), 0u);
  // RFC 3720 (iSCSI) B.4 test vectors.
  std::string zeros(32, '\0'), ones(32, '\xff'), inc(32, '\0'), dec(32, '\0');
  for (int i = 0; i < 32; ++i) {
    inc[i] = static_cast<char>(i);
    dec[i] = static_cast<char>(31 - i);
  }
  EXPECT_EQ(waymo::crc32c(zeros.data(), 32), 0x8A9136AAu);
  EXPECT_EQ(waymo::crc32c(ones.data(), 32), 0x62A8AB43u);
  EXPECT_EQ(waymo::crc32c(inc.data(), 32), 0x46DD794Eu);
  EXPECT_EQ(waymo::crc32c(dec.data(), 32), 0x113FDB5Cu);
  // Continuation, any split (slicing-by-8 and the byte loop agree).
  const std::string text = "The quick brown fox jumps over the lazy dog, 0123456789 times.";
  const uint32_t whole = waymo::crc32c(text.data(), text.size());
  for (size_t cut = 0; cut <= text.size(); ++cut) {
    EXPECT_EQ(waymo::crc32c(text.data() + cut, text.size() - cut, waymo::crc32c(text.data(), cut)), whole) << cut;
  }
  // TFRecord's mask.
  EXPECT_EQ(waymo::masked_crc32c("", 0), 0xA282EAD8u);
  const uint32_t c = 0xE3069283u;
  EXPECT_EQ(waymo::masked_crc32c("123456789", 9), ((c >> 15) | (c << 17)) + 0xA282EAD8u);
}

TEST(TfRecord, FramingRoundTripAndErrors) {
  const std::vector<std::string> payloads{"first", "", std::string(1000, 'x')};
  std::string file;
  for (const auto& p : payloads) file += waymo::tfrecord_record(p);
  const auto* data = reinterpret_cast<const uint8_t*>(file.data());
  const auto spans = waymo::scan_tfrecord(data, file.size(), "seg.tfrecord");
  ASSERT_EQ(spans.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(file.substr(spans[i].offset, spans[i].size), payloads[i]);
  }
  EXPECT_EQ(spans[1].offset, 12u + 5 + 4 + 12);
  EXPECT_TRUE(waymo::scan_tfrecord(data, 0, "empty.tfrecord").empty());
  const auto scan = [](const std::string& bytes, bool check_data = true) {
    waymo::scan_tfrecord(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), "seg.tfrecord", check_data);
  };
  // truncated: inside a header, inside the data, inside the data CRC
  expect_error([&] { scan(file.substr(0, file.size() - 1)); }, "seg.tfrecord", "record 2: truncated record");
  expect_error([&] { scan(file.substr(0, 12 + 5 + 4 + 7)); }, "seg.tfrecord", "record 1: truncated record header");
  expect_error([&] { scan(file.substr(0, 12 + 3)); }, "seg.tfrecord", "record 0: truncated record");
  // corrupted length CRC / length / data / data CRC
  std::string bad = file;
  bad[8] ^= 0x01;
  expect_error([&] { scan(bad); }, "seg.tfrecord", "record 0: length CRC mismatch");
  bad = file;
  bad[spans[1].offset - 12] ^= 0x40;  // record 1's length
  expect_error([&] { scan(bad); }, "seg.tfrecord", "record 1: length CRC mismatch");
  bad = file;
  bad[spans[2].offset + 500] ^= 0x10;
  expect_error([&] { scan(bad); }, "seg.tfrecord", "record 2: data CRC mismatch");
  EXPECT_NO_THROW(scan(bad, /*check_data=*/false));
  expect_error([&] { waymo::check_record_crc(reinterpret_cast<const uint8_t*>(bad.data()), bad.size(), spans[2], 2, "seg.tfrecord"); },
               "seg.tfrecord", "record 2: data CRC mismatch");
  bad = file;
  bad[spans[0].offset + spans[0].size] ^= 0x01;  // record 0's data CRC
  expect_error([&] { scan(bad); }, "seg.tfrecord", "record 0: data CRC mismatch");
  // A huge length (with a matching CRC) is truncation, not an allocation.
  std::string huge;
  for (int i = 0; i < 8; ++i) huge += '\xff';
  const uint32_t m = waymo::masked_crc32c(huge.data(), 8);
  huge.append(reinterpret_cast<const char*>(&m), 4);
  expect_error([&] { scan(huge + "data"); }, "seg.tfrecord", "record 0: truncated record");
  // garbage that is not a TFRecord
  expect_error([&] { scan(std::string("\x89PNG\r\n\x1a\n this is an image")); }, "seg.tfrecord", "length CRC mismatch");
}

TEST(Protobuf, WireFormatValues) {
  const std::string file = "f.tfrecord";
  Pb m;
  m.u(1, 300).d(2, -1.25).f(3, 0.5f).bytes(4, "abc").u(5, ~uint64_t(0)).doubles(6, {1, 2, 3}, true).doubles(6, {4}, false);
  m.tag(7, 2).raw_varint(3).raw_varint(1).raw_varint(150);  // packed varints 1, 150 (3 bytes)
  m.u(7, 9);
  EXPECT_EQ(Pb().u(1, 300).s, std::string("\x08\xac\x02", 3));  // the protobuf docs' example
  waymo::WireReader r(m.s, file, "Msg");
  std::vector<double> ds;
  std::vector<int64_t> vs;
  int seen = 0;
  while (r.next()) {
    ++seen;
    switch (r.number()) {
      case 1: EXPECT_EQ(r.varint("a"), 300u); break;
      case 2: EXPECT_EQ(r.fixed_double("b"), -1.25); break;
      case 3: EXPECT_EQ(r.fixed_float("c"), 0.5f); break;
      case 4: EXPECT_EQ(r.bytes("d"), "abc"); break;
      case 5: EXPECT_EQ(r.varint("e"), ~uint64_t(0)); break;
      case 6: r.append_doubles("f", ds); break;
      case 7: r.append_varints("g", vs); break;
      default: ADD_FAILURE() << r.number();
    }
  }
  EXPECT_EQ(seen, 9);
  EXPECT_EQ(ds, (std::vector<double>{1, 2, 3, 4}));
  EXPECT_EQ(vs, (std::vector<int64_t>{1, 150, 9}));
  // A wire-type mismatch names the field.
  // WireReader views its bytes: each message below outlives its reader.
  const std::string wrong_bytes = Pb().u(2, 5).s;
  waymo::WireReader wrong(wrong_bytes, file, "Msg");
  ASSERT_TRUE(wrong.next());
  expect_error([&] { wrong.fixed_double("pose_timestamp"); }, file, "Msg.pose_timestamp: expected wire type 1 (64-bit), got 0 (varint)");
  expect_error([&] { wrong.bytes("image"); }, file, "Msg.image: expected wire type 2");
  // A nested message's path.
  const std::string outer_bytes = Pb().msg(3, Pb().u(1, 2)).s;
  waymo::WireReader outer(outer_bytes, file, "Frame");
  ASSERT_TRUE(outer.next());
  auto inner = outer.message("images", "[0]");
  ASSERT_TRUE(inner.next());
  EXPECT_EQ(inner.where(), "Frame.images[0]");
}

TEST(Protobuf, BadWireInputIsAnError) {
  const std::string file = "bad.tfrecord";
  const auto all = [&](const std::string& bytes) {
    waymo::WireReader r(bytes, file, "record 7: Frame");
    while (r.next()) {
    }
  };
  expect_error([&] { all(std::string(11, '\xff')); }, file, "bad varint");
  expect_error([&] { all("\x08\xff\xff\xff\xff\xff\xff\xff\xff\xff\x7f"); }, file, "more than 64 bits");
  expect_error([&] { all("\x08\x80"); }, file, "truncated varint");
  expect_error([&] { all("\x08"); }, file, "truncated varint (field 1)");
  expect_error([&] { all(std::string("\x22\x05" "ab", 4)); }, file, "record 7: Frame: field 4: length 5 runs past the end");
  expect_error([&] { all(std::string("\x22\xff\xff\xff\xff\x0f", 6)); }, file, "runs past the end");
  expect_error([&] { all(std::string("\x11\x01\x02", 3)); }, file, "truncated 64-bit");
  expect_error([&] { all(std::string("\x1d\x01", 2)); }, file, "truncated 32-bit");
  expect_error([&] { all(std::string("\x0b", 1)); }, file, "unsupported wire type 3 (start group)");
  expect_error([&] { all(std::string("\x0e\x00", 2)); }, file, "unsupported wire type 6/7");
  expect_error([&] { all(std::string("\x00\x00", 2)); }, file, "invalid field number 0");
  // packed payloads of the wrong length
  std::vector<double> d;
  const std::string doubles_bytes = Pb().bytes(2, "1234567").s;
  waymo::WireReader r(doubles_bytes, file, "T");
  ASSERT_TRUE(r.next());
  expect_error([&] { r.append_doubles("transform", d); }, file, "T.transform: packed doubles: length 7 is not a multiple of 8");
  // An empty packed field adds nothing (found by fuzz_waymo_range_image: memcpy got null pointers).
  std::vector<float> floats;
  std::vector<double> doubles;
  const std::string empty_bytes = Pb().bytes(1, "").s;
  waymo::WireReader empty(empty_bytes, file, "E");
  ASSERT_TRUE(empty.next());
  empty.append_floats("values", floats);
  empty.append_doubles("values", doubles);
  EXPECT_TRUE(floats.empty());
  EXPECT_TRUE(doubles.empty());
  std::vector<int64_t> v;
  const std::string varints_bytes = Pb().bytes(1, "\x80").s;
  waymo::WireReader rv(varints_bytes, file, "S");
  ASSERT_TRUE(rv.next());
  expect_error([&] { rv.append_varints("dims", v); }, file, "S.dims: truncated varint");
}

TEST(Protobuf, FrameDecodingAndGarbage) {
  ScratchDir dir;
  Segment seg;
  seg.jpeg = "not really a jpeg";
  const std::string bytes = seg.frame(0);
  const auto f = waymo::parse_frame(bytes, "seg.tfrecord", 0);
  EXPECT_EQ(f.context_name, "synthetic_segment_0001");
  ASSERT_EQ(f.camera_calibrations.size(), 2u);
  EXPECT_EQ(f.camera_calibrations[1].name, waymo::kFrontLeft);
  EXPECT_EQ(f.camera_calibrations[1].intrinsic.size(), 9u);  // packed
  EXPECT_EQ(f.camera_calibrations[0].intrinsic[2], 32.0);     // unpacked
  EXPECT_EQ(f.camera_calibrations[0].extrinsic.size(), 16u);
  EXPECT_EQ(f.camera_calibrations[0].width, 64);
  ASSERT_EQ(f.laser_calibrations.size(), 1u);
  EXPECT_EQ(f.laser_calibrations[0].beam_inclinations, (std::vector<double>{-0.05, 0.02}));
  EXPECT_EQ(f.timestamp_micros, 1000000000000000);
  EXPECT_TRUE(waymo::to_matrix(f.pose).isApprox(Segment::frame_pose(0)));
  ASSERT_EQ(f.images.size(), 2u);
  EXPECT_EQ(f.images[0].image, "not really a jpeg");
  EXPECT_DOUBLE_EQ(f.images[1].pose_timestamp, 1e9);
  ASSERT_EQ(f.lasers.size(), 2u);
  EXPECT_FALSE(f.lasers[0].ri_return1.range_image_compressed.empty());
  EXPECT_TRUE(f.lasers[1].ri_return1.range_image_compressed.empty());
  // Every truncation of a valid frame either decodes (a prefix can be a valid message) or is a
  // trig::Error naming the file and record — never a crash.
  int errors = 0;
  for (size_t n = 0; n < bytes.size(); n += 7) {
    try {
      waymo::parse_frame(std::string_view(bytes.data(), n), "seg.tfrecord", 4);
    } catch (const Error& e) {
      ++errors;
      EXPECT_NE(std::string(e.what()).find("seg.tfrecord: record 4: Frame"), std::string::npos) << e.what();
    }
  }
  EXPECT_GT(errors, 10);
  // Random byte flips, the same.
  auto gen = at::make_generator<at::CPUGeneratorImpl>(7);
  for (int trial = 0; trial < 300; ++trial) {
    std::string b = bytes;
    const auto pos = at::randint(0, static_cast<int64_t>(b.size()), {3}, gen, at::kLong);
    for (int i = 0; i < 3; ++i) b[pos[i].item<int64_t>()] ^= static_cast<char>(1 + trial % 255);
    try {
      waymo::parse_frame(b, "seg.tfrecord", 0);
    } catch (const Error&) {
    }
  }
  // Field-level checks.
  Pb cc;
  cc.u(1, 1).doubles(2, {1, 2, 3, 4, 5, 6, 7, 8}, false);
  const std::string eight = Pb().msg(1, Pb().msg(2, cc)).s;
  expect_error([&] { waymo::parse_frame(eight, "seg.tfrecord", 3); }, "seg.tfrecord",
               "record 3: Frame.context.camera_calibrations[0].intrinsic: expected 9 values");
  const std::string t15 = Pb().msg(3, Pb().doubles(1, std::vector<double>(15, 1.0), true)).s;
  expect_error([&] { waymo::parse_frame(t15, "seg.tfrecord", 0); }, "seg.tfrecord", "Frame.pose.transform: expected 16 values");
  const std::string wrong_type = Pb().msg(4, Pb().u(2, 5)).s;  // image as a varint
  expect_error([&] { waymo::parse_frame(wrong_type, "seg.tfrecord", 0); }, "seg.tfrecord", "Frame.images[0].image: expected wire type 2");
  const std::string deprecated = Pb().msg(5, Pb().u(1, 1).msg(2, Pb().bytes(1, "x"))).s;
  expect_error([&] { waymo::parse_frame(deprecated, "seg.tfrecord", 0); }, "seg.tfrecord", "deprecated uncompressed range_image");
}

TEST(Waymo, MatrixFloatAndZlibErrors) {
  const std::string f = "seg.tfrecord", w = "record 0: Frame.lasers(TOP).ri_return1.range_image_compressed";
  const auto m = waymo::decode_matrix_float(zlib_compress(matrix_float({1, 2, 3}, {1, 2, 3, 4, 5, 6})), f, w);
  EXPECT_EQ(m.shape, (std::vector<int64_t>{1, 2, 3}));
  EXPECT_EQ(m.data[5], 6.f);
  expect_error([&] { waymo::decode_matrix_float("definitely not zlib", f, w); }, f, w + ": zlib:");
  const std::string z = zlib_compress(matrix_float({1, 2, 3}, {1, 2, 3, 4, 5, 6}));
  expect_error([&] { waymo::decode_matrix_float(z.substr(0, z.size() - 6), f, w); }, f, "zlib: truncated");
  expect_error([&] { waymo::decode_matrix_float(z + "junk", f, w); }, f, "trailing bytes");
  expect_error([&] { waymo::decode_matrix_float("", f, w); }, f, "empty zlib stream");
  expect_error([&] { waymo::decode_matrix_float(zlib_compress(matrix_float({2, 2, 3}, {1, 2, 3})), f, w); }, f,
               "shape [2, 2, 3] needs 12 values, the matrix holds 3");
  expect_error([&] { waymo::decode_matrix_float(zlib_compress(matrix_float({6}, {1, 2, 3, 4, 5, 6})), f, w); }, f, "3-D");
  expect_error([&] { waymo::decode_matrix_float(zlib_compress("\x0a\x09xx"), f, w); }, f, "(MatrixFloat)");
}

TEST(Waymo, RangeImageToPoints) {
  const std::string f = "seg.tfrecord";
  waymo::LaserCalibration calib;
  calib.name = waymo::kTop;
  calib.beam_inclinations = {-0.1, 0.1};
  const auto identity = [] {
    std::vector<double> v(16, 0.0);
    v[0] = v[5] = v[10] = v[15] = 1;
    return v;
  };
  calib.extrinsic = identity();
  waymo::MatrixFloat ri;
  ri.shape = {2, 4, 2};
  ri.data.assign(16, 0.f);
  ri.data[(0 * 4 + 1) * 2] = 10.f;   // row 0 (incl +0.1), col 1: azimuth (2.5/4·2 − 1)·π = +45°
  ri.data[(1 * 4 + 3) * 2] = 5.f;    // row 1 (incl −0.1), col 3: azimuth −135°
  ri.data[(1 * 4 + 0) * 2 + 1] = 9;  // a second channel value without range: ignored
  auto p = waymo::range_image_to_points(ri, calib, nullptr, nullptr, f, "w");
  ASSERT_EQ(p.sizes(), (at::IntArrayRef{2, 3}));
  const double h = 10 * std::cos(0.1) * std::sqrt(0.5);
  EXPECT_NEAR(p[0][0].item<double>(), h, 1e-9);
  EXPECT_NEAR(p[0][1].item<double>(), h, 1e-9);
  EXPECT_NEAR(p[0][2].item<double>(), 10 * std::sin(0.1), 1e-9);
  const double h5 = 5 * std::cos(0.1) * std::sqrt(0.5);
  EXPECT_NEAR(p[1][0].item<double>(), -h5, 1e-9);
  EXPECT_NEAR(p[1][1].item<double>(), -h5, 1e-9);
  EXPECT_NEAR(p[1][2].item<double>(), -5 * std::sin(0.1), 1e-9);
  // Uniform inclinations from min/max: rows at min + (r + ½)/H·(max − min), reversed.
  auto uniform = calib;
  uniform.beam_inclinations.clear();
  uniform.beam_inclination_min = -0.2;
  uniform.beam_inclination_max = 0.2;  // rows → −0.1, +0.1, reversed → +0.1, −0.1: the same as above
  EXPECT_TRUE(at::allclose(waymo::range_image_to_points(ri, uniform, nullptr, nullptr, f, "w"), p));
  // A yawed extrinsic: azimuth is corrected by the extrinsic yaw, so the point keeps its vehicle-frame
  // direction and only the translation adds.
  auto yawed = calib;
  const Eigen::Matrix4d e = pose_of(0.7, Eigen::Vector3d(1, 2, 3));
  for (int i = 0; i < 16; ++i) yawed.extrinsic[i] = e(i / 4, i % 4);
  const auto q = waymo::range_image_to_points(ri, yawed, nullptr, nullptr, f, "w");
  EXPECT_NEAR(q[0][0].item<double>(), h + 1, 1e-9);
  EXPECT_NEAR(q[0][1].item<double>(), h + 2, 1e-9);
  EXPECT_NEAR(q[0][2].item<double>(), 10 * std::sin(0.1) + 3, 1e-9);
  // Per-pixel poses: each point goes to the world with its pixel's pose, then back with Frame.pose.
  waymo::MatrixFloat pp;
  pp.shape = {2, 4, 6};
  pp.data.assign(48, 0.f);
  for (int i = 0; i < 8; ++i) {
    pp.data[i * 6 + 2] = 0.5f;   // yaw
    pp.data[i * 6 + 3] = 10.5f;  // x
  }
  const Eigen::Matrix4d frame_pose = pose_of(0.5, Eigen::Vector3d(10, 0, 0));
  const auto r = waymo::range_image_to_points(ri, calib, &pp, &frame_pose, f, "w");
  // The pixel pose is the frame pose moved 0.5 m along world x: in the vehicle frame that is
  // R(0.5)ᵀ·(0.5, 0, 0).
  EXPECT_NEAR(r[0][0].item<double>(), h + 0.5 * std::cos(0.5), 1e-5);
  EXPECT_NEAR(r[0][1].item<double>(), h - 0.5 * std::sin(0.5), 1e-5);
  EXPECT_NEAR(r[0][2].item<double>(), 10 * std::sin(0.1), 1e-5);
  // Errors name the file and field.
  auto wrong = calib;
  wrong.beam_inclinations = {0.1, 0.2, 0.3};
  expect_error([&] { waymo::range_image_to_points(ri, wrong, nullptr, nullptr, f, "record 2: TOP"); }, f,
               "record 2: TOP: laser TOP has 3 beam inclinations for a range image of 2 rows");
  auto none = calib;
  none.beam_inclinations.clear();
  expect_error([&] { waymo::range_image_to_points(ri, none, nullptr, nullptr, f, "w"); }, f, "neither beam_inclinations");
  auto no_ext = calib;
  no_ext.extrinsic.clear();
  expect_error([&] { waymo::range_image_to_points(ri, no_ext, nullptr, nullptr, f, "w"); }, f, "has no extrinsic");
  waymo::MatrixFloat small_pose = pp;
  small_pose.shape = {1, 8, 6};
  expect_error([&] { waymo::range_image_to_points(ri, calib, &small_pose, &frame_pose, f, "w"); }, f, "[2, 4, 6]");
}

TEST(Waymo, CameraAxesAndIntrinsics) {
  // OpenCV forward (+z) is Waymo forward (+x); right (+x) is −y (Waymo y is left); down (+y) is −z.
  const Eigen::Matrix4d& m = waymo::waymo_cam_from_opencv();
  EXPECT_TRUE((m.topLeftCorner<3, 3>() * Eigen::Vector3d(0, 0, 1)).isApprox(Eigen::Vector3d(1, 0, 0)));
  EXPECT_TRUE((m.topLeftCorner<3, 3>() * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(0, -1, 0)));
  EXPECT_TRUE((m.topLeftCorner<3, 3>() * Eigen::Vector3d(0, 1, 0)).isApprox(Eigen::Vector3d(0, 0, -1)));
  EXPECT_TRUE(geometry::is_rigid(m));
  waymo::CameraCalibration c;
  c.intrinsic = {2000, 2010, 960, 640, 0.1, -0.2, 0.001, 0.002, 0.03};
  const Eigen::Matrix3d K = waymo::intrinsic_matrix(c);
  EXPECT_EQ(K(0, 0), 2000);
  EXPECT_EQ(K(1, 1), 2010);
  EXPECT_EQ(K(0, 2), 960);
  EXPECT_EQ(K(1, 2), 640);
  EXPECT_EQ(K(0, 1), 0);
  EXPECT_EQ(K(2, 2), 1);
  EXPECT_EQ(waymo::distortion_coeffs(c), (std::vector<double>{0.1, -0.2, 0.001, 0.002, 0.03}));
  EXPECT_EQ(waymo::camera_name(waymo::kSideRight), "SIDE_RIGHT");
  EXPECT_EQ(waymo::laser_name(waymo::kTop), "TOP");
  EXPECT_EQ(waymo::camera_name(9), "UNKNOWN(9)");
}

TEST(Waymo, SyntheticSegmentEndToEnd) {
  ScratchDir dir;
  const auto path = write_segment(dir, Segment{});
  register_waymo_reader();
  ReaderOptions ro;
  ro.type = "waymo";
  ro.root = dir.path().string();
  ro.extra = {{"cameras", "FRONT,front_left"}};  // the segment has these two of the five
  const auto s2 = open_scenes(ro);
  ASSERT_EQ(s2.size(), 1u);
  const auto& i2 = s2[0]->info();
  EXPECT_EQ(i2.dataset, "waymo");
  EXPECT_EQ(i2.scene, "synthetic_segment_0001");
  ASSERT_EQ(i2.frames.size(), 2u);  // records 0 and 5 of 6 (10 Hz → 2 Hz)
  EXPECT_EQ(i2.frames[1].timestamp_us, 1000000000500000);
  EXPECT_TRUE(i2.frames[1].world_from_ego.isApprox(Segment::frame_pose(5)));
  ASSERT_EQ(i2.cameras.size(), 2u);
  EXPECT_EQ(i2.cameras[0].name, "FRONT");
  EXPECT_EQ(i2.cameras[1].name, "FRONT_LEFT");
  EXPECT_EQ(i2.cameras[0].width, 64);
  EXPECT_EQ(i2.cameras[0].height, 48);
  EXPECT_EQ(i2.cameras[0].K(0, 0), 50);
  EXPECT_EQ(i2.cameras[0].K(1, 2), 24);
  // ego_from_cam = vehicle_from_waymo_cam · waymo_cam_from_opencv: FRONT's optical axis is vehicle +x,
  // FRONT_LEFT's points 45° to the left.
  EXPECT_TRUE((i2.cameras[0].ego_from_cam.block<3, 1>(0, 2).isApprox(Eigen::Vector3d(1, 0, 0))));
  EXPECT_TRUE((i2.cameras[1].ego_from_cam.block<3, 1>(0, 2).isApprox(Eigen::Vector3d(std::sqrt(0.5), std::sqrt(0.5), 0))));
  EXPECT_TRUE((i2.cameras[0].ego_from_cam.block<3, 1>(0, 3).isApprox(Eigen::Vector3d(1.5, 0, 2))));
  ASSERT_EQ(i2.frames[0].depth.size(), 2u);
  // Images: the JPEG at the calibrated size (no distortion: as decoded).
  const auto img = s2[0]->image(1, 0);
  ASSERT_EQ(img.sizes(), (at::IntArrayRef{3, 48, 64}));
  EXPECT_TRUE(at::allclose(img, io::decode_image_rgb(test_jpeg(dir), "jpeg")));
  // Depth: the two TOP returns project where the hand computation says.
  const auto d = s2[0]->depth(0, 0);
  ASSERT_EQ(d.sizes(), (at::IntArrayRef{48, 64}));
  EXPECT_EQ((d > 0).sum().item<int64_t>(), 2);
  expect_point_in_front(d, top_point(20, 0, 3), 0);
  expect_point_in_front(d, top_point(10, 0, 3), 0);
  // FRONT_LEFT (yaw 45°) sees both returns in the same pixel: the nearer one is kept.
  {
    const auto dl = s2[0]->depth(1, 1);
    EXPECT_EQ((dl > 0).sum().item<int64_t>(), 1);
    const Eigen::Vector3d c = Eigen::AngleAxisd(-M_PI / 4, Eigen::Vector3d::UnitZ()) * (top_point(10, 0, 3) - Eigen::Vector3d(1.5, 0.5, 2));
    const auto u = std::lround(50 * (-c.y() / c.x()) + 32), v = std::lround(50 * (-c.z() / c.x()) + 24);
    EXPECT_NEAR(dl[v][u].item<float>(), c.x(), 1e-4);
  }
  // returns: first → one point.
  ro.extra["returns"] = "first";
  EXPECT_EQ((open_scenes(ro)[0]->depth(0, 0) > 0).sum().item<int64_t>(), 1);
  // lasers: FRONT only (it has no range image) → no depth for any frame.
  ro.extra["lasers"] = "FRONT";
  const auto no_lidar = open_scenes(ro);
  EXPECT_TRUE(no_lidar[0]->info().frames[0].depth.empty());
  EXPECT_FALSE(no_lidar[0]->depth(0, 0).defined());
  // frame_step 1 → all six records; the file itself as root; a split list.
  ReaderOptions one;
  one.type = "waymo";
  one.root = path.string();
  one.extra = {{"cameras", "FRONT"}, {"frame_step", "1"}, {"lasers", "all"}};
  EXPECT_EQ(open_scenes(one)[0]->info().frames.size(), 6u);
  write_bytes(dir / "list.txt", "# segments\nsegment\n");
  one.root = dir.path().string();
  one.split = (dir / "list.txt").string();
  EXPECT_EQ(open_scenes(one).size(), 1u);
  write_bytes(dir / "list2.txt", "other_segment\n");
  one.split = (dir / "list2.txt").string();
  expect_error([&] { open_scenes(one); }, "list2.txt", "segment 'other_segment' has no .tfrecord");
  one.split = "validation";
  expect_error([&] { open_scenes(one); }, "validation", "neither a folder");
  // The default five cameras: SIDE cameras are missing.
  ReaderOptions five = ro;
  five.extra.clear();
  expect_error([&] { open_scenes(five); }, "segment.tfrecord", "record 0: Frame.context.camera_calibrations: no calibration for camera FRONT_RIGHT");
}

TEST(Waymo, MotionCompensationAndUndistortion) {
  ScratchDir dir;
  Segment seg;
  seg.camera_ahead_m = 1.0;  // the vehicle is 1 m further along x when the cameras fire
  const auto scene = waymo::open_segment(write_segment(dir, seg), [] {
    waymo::Options o;
    o.cameras = {waymo::kFront};
    return o;
  }());
  expect_point_in_front(scene->depth(0, 0), top_point(20, 0, 3), 1.0);
  Segment distorted;
  distorted.distortion = {-0.3, 0.1, 0.0, 0.0, 0.0};
  const auto s2 = waymo::open_segment(write_segment(dir, distorted, "d.tfrecord"), [] {
    waymo::Options o;
    o.cameras = {waymo::kFront};
    return o;
  }());
  const auto plain = io::decode_image_rgb(test_jpeg(dir), "jpeg");
  const auto undistorted = s2->image(0, 0);
  ASSERT_EQ(undistorted.sizes(), plain.sizes());
  EXPECT_GT((undistorted - plain).abs().mean().item<float>(), 0.005f);
  // the principal point does not move
  EXPECT_NEAR(undistorted[0][24][32].item<float>(), plain[0][24][32].item<float>(), 0.03);
}

TEST(Waymo, BadSegmentsAreErrors) {
  ScratchDir dir;
  waymo::Options front;
  front.cameras = {waymo::kFront, waymo::kFrontLeft};
  const auto open = [&](const Segment& seg) { return waymo::open_segment(write_segment(dir, seg), front); };
  const std::string file = "segment.tfrecord";
  {
    Segment s;
    s.drop_front_left_image_in_record5 = true;
    expect_error([&] { open(s); }, file, "record 5: Frame.images: no image for camera FRONT_LEFT (the frame has FRONT)");
  }
  {
    Segment s;
    s.drop_pose_in_record5 = true;
    expect_error([&] { open(s); }, file, "record 5: Frame.pose: missing");
  }
  {
    Segment s;
    s.intrinsic_count = 8;
    expect_error([&] { open(s); }, file, "intrinsic: expected 9 values");
  }
  {
    Segment s;
    s.skewed_extrinsic = true;
    expect_error([&] { open(s); }, file, "camera_calibrations(FRONT).extrinsic: is not a rigid transform");
  }
  {
    Segment s;
    s.change_calibration_in_record5 = true;
    expect_error([&] { open(s); }, file, "record 5: Frame.context.camera_calibrations(FRONT): differs from the calibration of record 0");
  }
  {
    Segment s;
    s.range_image = "zlib? no.";
    const auto scene = open(s);  // structure decodes; the range image is inflated on use
    expect_error([&] { scene->depth(0, 0); }, file, "record 0: Frame.lasers(TOP).ri_return1.range_image_compressed: zlib:");
  }
  {
    Segment s;
    s.range_image = zlib_compress(matrix_float({3, 8, 4}, std::vector<float>(96, 1.f)));
    expect_error([&] { open(s)->depth(0, 0); }, file, "has 2 beam inclinations for a range image of 3 rows");
  }
  {
    Segment s;
    s.top_pose = false;
    expect_error([&] { open(s)->depth(0, 0); }, file, "no range_image_pose_compressed");
  }
  {
    Segment s;
    s.jpeg = "not a jpeg";
    expect_error([&] { open(s)->image(0, 0); }, file, "record 0: FRONT image");
  }
  // Framing and CRCs of the file.
  Segment good;
  good.jpeg = test_jpeg(dir);
  const std::string bytes = good.bytes();
  const auto spans = waymo::scan_tfrecord(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), file);
  ASSERT_EQ(spans.size(), 6u);
  const auto open_bytes = [&](const std::string& b) {
    write_bytes(dir / "segment.tfrecord", b);
    return waymo::open_segment(dir / "segment.tfrecord", front);
  };
  std::string b = bytes;
  b[spans[3].offset - 12 + 2] ^= 0x01;  // record 3's length
  expect_error([&] { open_bytes(b); }, file, "record 3: length CRC mismatch");
  expect_error([&] { open_bytes(bytes.substr(0, spans[4].offset + 100)); }, file, "record 4: truncated record");
  b = bytes;
  const size_t jpeg_at = bytes.find(good.jpeg.substr(100, 32), spans[0].offset);
  ASSERT_LT(jpeg_at, spans[0].offset + spans[0].size);
  b[jpeg_at] ^= 0x20;  // inside record 0's JPEG: the structure decodes, the data CRC does not match
  const auto scene = open_bytes(b);
  expect_error([&] { scene->image(0, 0); }, file, "record 0: data CRC mismatch");
  expect_error([&] { scene->depth(0, 1); }, file, "record 0: data CRC mismatch");
  EXPECT_NO_THROW(scene->image(1, 0));  // record 5 is intact
  b = bytes;
  b[spans[5].offset + 1] ^= 0x7f;  // record 5's structure: reported as its CRC failure
  expect_error([&] { open_bytes(b); }, file, "record 5: data CRC mismatch");
  // A structurally broken frame with valid CRCs: the decoding error names record and field.
  std::string broken;
  for (int k = 0; k < 6; ++k) broken += waymo::tfrecord_record(k == 5 ? good.frame(k) + "\x22\x7f" : good.frame(k));
  expect_error([&] { open_bytes(broken); }, file, "record 5: Frame: field 4: length 127 runs past the end");
  expect_error([&] { open_bytes(""); }, file, "no records");
  expect_error([&] { waymo::open_segment(dir / "absent.tfrecord", front); }, "absent.tfrecord", "");
  ReaderOptions ro;
  ro.root = dir.path().string();
  ro.extra = {{"cameras", "FRONT,REAR"}};
  expect_error([&] { waymo::open_dataset(ro); }, dir.path().string(), "extra.cameras: unknown name 'REAR'");
  ro.extra = {{"lasers", "TOP,BOTTOM"}};
  expect_error([&] { waymo::open_dataset(ro); }, dir.path().string(), "unknown name 'BOTTOM'");
  ro.extra = {{"returns", "second"}};
  expect_error([&] { waymo::open_dataset(ro); }, dir.path().string(), "'both' or 'first'");
  ro.extra = {{"frame_step", "-5"}};
  expect_error([&] { waymo::open_dataset(ro); }, dir.path().string(), "positive integer");
  ro.extra = {{"camera", "FRONT"}};
  expect_error([&] { waymo::open_dataset(ro); }, dir.path().string(), "unknown option");
  ScratchDir empty;
  ro.extra.clear();
  ro.root = empty.path().string();
  expect_error([&] { waymo::open_dataset(ro); }, empty.path().string(), "no .tfrecord files");
}

// ==== Waymo: the real fixtures =======================================================================

TEST(DataWaymo, PvpsFrameCamerasCalibrationAndImages) {
  TRIG_REQUIRE_SHARED(path, kPvps);
  // Both CRCs of the one record check.
  const io::MappedFile mapped(path);
  const auto spans = waymo::scan_tfrecord(mapped.data(), mapped.size(), path.string(), /*check_data=*/true);
  ASSERT_EQ(spans.size(), 1u);
  EXPECT_EQ(spans[0].size, 2168758u);
  register_waymo_reader();
  ReaderOptions ro;
  ro.type = "waymo";
  ro.root = path.parent_path().string();
  const auto scenes = open_scenes(ro);
  ASSERT_EQ(scenes.size(), 1u);
  const auto& info = scenes[0]->info();
  EXPECT_EQ(info.scene, "1024360143612057520_3580_000_3600_000");
  ASSERT_EQ(info.frames.size(), 1u);
  EXPECT_EQ(info.frames[0].timestamp_us, 1553735853462203);
  const std::vector<std::string> order{"FRONT", "FRONT_LEFT", "FRONT_RIGHT", "SIDE_LEFT", "SIDE_RIGHT"};
  ASSERT_EQ(info.cameras.size(), 5u);
  for (size_t c = 0; c < 5; ++c) {
    EXPECT_EQ(info.cameras[c].name, order[c]);
    EXPECT_EQ(info.cameras[c].width, 1920);
    EXPECT_EQ(info.cameras[c].height, c < 3 ? 1280 : 886);
    EXPECT_TRUE(geometry::is_rigid(info.cameras[c].ego_from_cam));
  }
  // FRONT's K from its intrinsic [f_u, f_v, c_u, c_v, ...] (values as stored, decoded by protoc).
  const auto& K = info.cameras[0].K;
  EXPECT_DOUBLE_EQ(K(0, 0), 2044.5083584358413);
  EXPECT_DOUBLE_EQ(K(1, 1), 2044.5083584358413);
  EXPECT_DOUBLE_EQ(K(0, 2), 949.5746451352071);
  EXPECT_DOUBLE_EQ(K(1, 2), 633.2422462156501);
  // The FRONT extrinsic's rotation is ≈ identity: its OpenCV optical axis is vehicle +x; the left
  // cameras look left (+y), the right ones right; translation x = 1.5386 m as stored.
  EXPECT_GT(info.cameras[0].ego_from_cam(0, 2), 0.99);
  EXPECT_NEAR(info.cameras[0].ego_from_cam(0, 3), 1.5386347086190375, 1e-12);
  EXPECT_GT(info.cameras[1].ego_from_cam(1, 2), 0.5);
  EXPECT_LT(info.cameras[2].ego_from_cam(1, 2), -0.5);
  EXPECT_GT(info.cameras[3].ego_from_cam(1, 2), 0.9);
  EXPECT_LT(info.cameras[4].ego_from_cam(1, 2), -0.9);
  EXPECT_TRUE(geometry::is_rigid(info.frames[0].world_from_ego));
  // The lasers are empty in this fixture: no depth.
  EXPECT_TRUE(info.frames[0].depth.empty());
  EXPECT_FALSE(scenes[0]->depth(0, 0).defined());
  for (size_t c = 0; c < 5; ++c) {
    const auto img = scenes[0]->image(0, c);
    ASSERT_EQ(img.sizes(), (at::IntArrayRef{3, info.cameras[c].height, 1920})) << c;
    EXPECT_GT(img.mean().item<float>(), 0.05f) << c;
  }
}

TEST(ModelView, WaymoPvpsFrameStaysWithinThePixelBound) {
  TRIG_REQUIRE_SHARED(path, kPvps);
  register_waymo_reader();
  ReaderOptions ro;
  ro.type = "waymo";
  ro.root = path.parent_path().string();
  const auto scenes = open_scenes(ro);
  ASSERT_EQ(scenes.size(), 1u);
  for (size_t c : {0u, 3u}) {
    ResizeOptions o;
    const auto& cam = scenes[0]->info().cameras[c];
    o.height = resized_height(cam.width, cam.height, o);
    test::expect_model_view_matches_reference(*scenes[0], 0, c, o, "waymo " + cam.name);
  }
}

TEST(DataWaymo, PvpsCorruptedCopies) {
  TRIG_REQUIRE_SHARED(path, kPvps);
  const std::string bytes = test::read_bytes(path);
  ScratchDir dir;
  const auto open = [&](const std::string& b) {
    write_bytes(dir / "seg.tfrecord", b);
    return waymo::open_segment(dir / "seg.tfrecord", waymo::Options{});
  };
  std::string b = bytes;
  b[3] ^= 0x01;
  expect_error([&] { open(b); }, "seg.tfrecord", "record 0: length CRC mismatch");
  expect_error([&] { open(bytes.substr(0, bytes.size() - 2)); }, "seg.tfrecord", "record 0: truncated record");
  b = bytes;
  const size_t jpeg = b.find("\xff\xd8\xff\xe0");
  ASSERT_NE(jpeg, std::string::npos);
  b[jpeg + 5000] ^= 0x55;  // inside the FRONT JPEG
  const auto scene = open(b);
  expect_error([&] { scene->image(0, 0); }, "seg.tfrecord", "record 0: data CRC mismatch");
}

TEST(DataWaymo, MmdetValFrameHasCalibrationsButNoImages) {
  TRIG_REQUIRE_SHARED(path, kMmdetVal);
  const std::string bytes = test::read_bytes(path);
  const auto spans = waymo::scan_tfrecord(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), path.string());
  ASSERT_EQ(spans.size(), 1u);
  const auto f = waymo::parse_frame(std::string_view(bytes).substr(spans[0].offset, spans[0].size), path.string(), 0);
  EXPECT_EQ(f.context_name, "1071392229495085036_1844_790_1864_790");
  EXPECT_EQ(f.timestamp_micros, 1507315488219118);
  ASSERT_EQ(f.camera_calibrations.size(), 5u);
  EXPECT_EQ(f.camera_calibrations[0].name, waymo::kFront);
  EXPECT_DOUBLE_EQ(f.camera_calibrations[0].intrinsic[0], 2070.548265922831);
  EXPECT_DOUBLE_EQ(f.camera_calibrations[0].intrinsic[2], 958.2694085658668);
  EXPECT_EQ(f.camera_calibrations[3].height, 886);
  EXPECT_EQ(f.camera_calibrations[0].extrinsic.size(), 16u);
  ASSERT_EQ(f.laser_calibrations.size(), 5u);
  EXPECT_EQ(f.laser_calibrations[0].name, waymo::kLaserFront);  // stored in the order FRONT, REAR, SIDE_LEFT, SIDE_RIGHT, TOP
  EXPECT_EQ(f.laser_calibrations[4].name, waymo::kTop);
  EXPECT_EQ(f.laser_calibrations[4].extrinsic.size(), 16u);
  ASSERT_EQ(f.pose.size(), 16u);
  EXPECT_TRUE(geometry::is_rigid(waymo::to_matrix(f.pose)));
  EXPECT_TRUE(f.images.empty());
  EXPECT_TRUE(f.lasers.empty());
  // As a scene it is incomplete: the strict reader says what is missing.
  expect_error([&] { waymo::open_segment(path, waymo::Options{}); }, "val.tfrecord",
               "record 0: Frame.images: no image for camera FRONT (the frame has none)");
}

TEST(DataWaymo, DISABLED_Throughput) {
  TRIG_REQUIRE_SHARED(path, kPvps);
  const std::vector<ScenePtr> scenes{waymo::open_segment(path, waymo::Options{})};
  views_per_second(scenes, 1, 1);
  for (const int threads : {1, 2}) {
    std::printf("Waymo: %.2f views/s with %d thread(s) (image() + depth() + to_model_input: %.2f)\n",
                views_per_second(scenes, threads, 4), threads, views_per_second(scenes, threads, 4, true));
  }
}

}  // namespace trig::data
