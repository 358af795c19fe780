#pragma once
// DDAD in TRI's DGP format (reference/datasets.md §4), read natively: the scene-dataset JSON
// (scene_splits), each scene JSON (samples, datums by key), the calibration JSON (intrinsics,
// sensor→vehicle extrinsics) and the LiDAR `.npz` point clouds (ZIP via libzip + a `.npy` parser).
//
// Reader type "ddad". ReaderOptions:
//   root   a folder holding the scene-dataset JSON (`ddad.json`, else the only `scene_dataset*.json`
//          or `*.json` at its top level), or that JSON file itself.
//   split  "" = the union of all splits (in file order, without duplicates); "train" | "val" | "test" |
//          "train_overfit" or the DatasetSplit number "0".."3"; or the path of a text file listing
//          scene folder names (e.g. "000150"), one per line, '#' starts a comment.
//   max_scenes  0 = all.
//   extra  cameras          comma list (default CAMERA_01,CAMERA_05,CAMERA_06,CAMERA_07,CAMERA_08,CAMERA_09,
//                           DVGT's order, front first); matched case-insensitively, reported as given.
//          frame_step       keep every n-th sample (default 5: 10 Hz → 2 Hz).
//          lidar            the point-cloud datum name (default LIDAR, case-insensitive).
//          missing_cameras  error (default: a scene lacking a configured camera is a trig::Error naming
//                           the camera) | skip_scene (such scenes are skipped and each skip is logged).
//   Unknown extra keys are errors.
//
// Conventions (all verified on the fixture): DGP camera frames are OpenCV axes; extrinsics map sensor
// → vehicle (x forward, y left, z up); a datum's `pose` is that sensor's pose in the scene's world
// frame. Hence ego_from_cam = extrinsic(camera); world_from_ego(sample) = pose(LiDAR) ·
// inv(extrinsic(LiDAR)) (the first configured camera when the sample has no LiDAR); depth for a camera
// projects the sample's LiDAR points with cam_from_lidar = inv(pose(camera)) · pose(LiDAR) (the camera's
// own pose, so the ~50–90 ms LiDAR/camera offset is compensated) into K, z ∈ (1,150) m, nearest per pixel.
// Distortion coefficients (k1..k6, p1, p2), when present and non-zero, are removed from the image with
// undistort_image() keeping K, so the projection with K stays consistent.

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {

// Registers reader type "ddad".
void register_ddad_reader();

// Removes lens distortion from an image — float [3,H,W], or uint8 [H,W,3] (interleaved, several times
// faster) — with OpenCV's model, keeping the camera matrix K
// (cv::undistort with newCameraMatrix = K): the result is the pinhole image of intrinsics K. `coeffs`
// is OpenCV's order (k1, k2, p1, p2[, k3[, k4, k5, k6]]); source pixels outside the image give 0.
// The remap tables of the last few (K, coeffs, size) are cached.
at::Tensor undistort_image(const at::Tensor& image, const Eigen::Matrix3d& K, const std::vector<double>& coeffs);

namespace ddad {

// Parses a `.npy` (versions 1–3): magic, header dict {'descr', 'fortran_order', 'shape'}, C-order data
// of dtype '<f4' or '<f8' → a float32 / float64 tensor of that shape. Anything else (bad magic,
// unsupported version or dtype, Fortran order, structured dtype, malformed header, truncated or
// trailing data) is a trig::Error naming `file` and `member`.
at::Tensor parse_npy(std::string_view bytes, const std::string& file, const std::string& member);

// The bytes of one member of a ZIP archive (libzip; CRC checked); errors name the archive: not a zip,
// no such member (the members are listed), read / CRC failures.
std::string read_zip_member(const std::filesystem::path& archive, const std::string& member);

// A DGP point cloud: member `data.npy` of the `.npz`, a 2-D array [N, C≥3] (X, Y, Z, ...) →
// [N, C] float64.
at::Tensor read_npz_points(const std::filesystem::path& path);

// RFC-3339 UTC time "YYYY-MM-DDTHH:MM:SS[.fraction]Z" (protobuf-JSON Timestamp) → microseconds since
// the Unix epoch; trig::Error naming file/field otherwise.
int64_t parse_timestamp_us(const std::string& text, const std::string& file, const std::string& field);

struct Options {
  std::vector<std::string> cameras{"CAMERA_01", "CAMERA_05", "CAMERA_06", "CAMERA_07", "CAMERA_08", "CAMERA_09"};
  int64_t frame_step = 5;
  std::string lidar = "LIDAR";
  bool skip_incomplete_scenes = false;  // missing_cameras: skip_scene
};
// Reads and checks the reader-specific `extra` settings (unknown keys are errors).
Options parse_options(const ReaderOptions& options);

// Opens one DGP scene JSON (`scene_dir/scene_<sha1>.json`). `scene_id` names the scene (the folder
// name by default). Throws trig::Error for anything malformed, and for a missing configured camera.
ScenePtr open_scene(const std::filesystem::path& scene_json, const Options& options, const std::string& scene_id = "");

// All scenes of a DGP scene dataset per ReaderOptions (see the top of this file).
std::vector<ScenePtr> open_dataset(const ReaderOptions& options);

}  // namespace ddad
}  // namespace trig::data
