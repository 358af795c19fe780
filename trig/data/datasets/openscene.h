#pragma once
// OpenScene (nuPlan at 2 Hz) reader (DESIGN §5.2; reference/datasets.md §5).
//
// Layout: <logs>/<log_name>.pkl (meta_datas/<subset>/ in OpenScene, navsim_logs/<subset>/ in NAVSIM)
// and <sensor_blobs>/<log_name>/{CAM_*,MergedPointCloud}/... (paths in the pickle are relative to
// <sensor_blobs>). Each pickle is a list of per-frame dicts (2 Hz), read with the safe unpickler
// (trig/io/pickle.h; protocols 2-5, numpy arrays rebuilt from _reconstruct + BUILD state or
// _frombuffer, never executing anything). Frames are grouped into scenes by scene_token (in file
// order, timestamps increasing); Scene::info().scene = scene_name.
// Cameras (DVGT's order, view 0 = front): CAM_F0, CAM_B0, CAM_L0, CAM_L1, CAM_L2, CAM_R0, CAM_R1,
// CAM_R2. The JPEGs (1920x1080) are distorted (k1 k2 p1 p2 k3, OpenCV order); image() undistorts
// them as DVGT does (cv::getOptimalNewCameraMatrix with alpha = 0, then crop to the valid ROI), and
// CameraInfo holds the K and size of that undistorted image, which depth() also projects with.
// Transforms: lidar_from_cam = [sensor2lidar_rotation | sensor2lidar_translation] (per frame),
// ego_from_lidar = lidar2ego (4x4, or lidar2ego_translation + lidar2ego_rotation wxyz),
// world_from_ego = ego2global (4x4, or ego2global_translation + ego2global_rotation wxyz).
// CameraInfo::ego_from_cam is frame 0's ego_from_lidar · lidar_from_cam; ego_from_cam_at() gives
// each frame's own. Depth: the frame's MergedPointCloud .pcd (lidar frame) projected into the
// undistorted camera (z in (1,150) m, nearest point per pixel).
//
// ReaderOptions (type "openscene"): root = the OpenScene folder (openscene-v1.1/ holding meta_datas/
// and sensor_blobs/); split = a scene-list file (scene_name per line), "" = all; max_scenes; extra:
//   subset        mini | trainval | test | ...: logs = <root>/meta_datas/<subset>, sensor_blobs =
//                 <root>/sensor_blobs/<subset> (required unless both of the next two are given)
//   logs          a folder of .pkl files, or one .pkl
//   sensor_blobs  the folder the pickle's data_path / lidar_path are relative to
//   image_width, image_height   native JPEG size, default 1920 x 1080 (checked on every decode)
//   undistort     crop (default: DVGT's alpha = 0 + ROI crop) | keep_k (same K and size; the border
//                 pixels that have no source are black) | none (use the distorted image as is,
//                 only valid when the coefficients are all zero)
//   scenes, exclude, on_missing, check_files (default true: every image and .pcd must exist)
// Errors (a non-whitelisted global, truncated or malformed pickle, a missing key, an array of the
// wrong shape or dtype, a bad .pcd header or short data) are trig::Errors naming file and field.

#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "trig/data/scene.h"
#include "trig/io/pickle.h"

namespace trig::data {

// Registers the "openscene" reader type.
void register_openscene_reader();

// CAM_F0, CAM_B0, CAM_L0, CAM_L1, CAM_L2, CAM_R0, CAM_R1, CAM_R2.
const std::vector<std::string>& openscene_camera_names();

// ---- numpy values inside pickles -------------------------------------------------------------------

// The unpickler options for numpy-bearing pickles: whitelists exactly numpy{,.core,._core}
// .multiarray._reconstruct, numpy.ndarray, numpy.dtype, numpy{.core,._core}.numeric._frombuffer,
// numpy{.core,._core}.multiarray.scalar (all as generic Objects) and _codecs.encode (latin-1 text ->
// bytes, as protocol 2 stores binary data).
io::UnpickleOptions numpy_unpickle_options();
// Unpickles a whole file with those options.
io::PickleValue read_numpy_pickle(const std::filesystem::path& path);

struct NumpyArray {
  std::vector<int64_t> shape;  // () for a scalar
  std::string dtype;           // numpy kind + size, e.g. "f8", "i8", "b1", "U10", "O"
  std::vector<double> values;  // numeric arrays, row-major (C order)
  std::vector<std::string> strings;  // "U"/"S" arrays and object arrays of strings
  int64_t numel() const;
};
// Interprets a pickled value as an array: a numpy ndarray (either reconstruction), a numpy scalar,
// a Python number, or a (nested) list/tuple of numbers. Errors name file and field.
NumpyArray to_numpy_array(const io::PickleValue& value, const std::string& file, const std::string& field);
// The same, requiring a numeric array of exactly rows x cols elements (a vector when cols == 1 may be
// shaped (rows,) or (rows,1)); row-major.
Eigen::MatrixXd to_matrix(const io::PickleValue& value, const std::string& file, const std::string& field, int64_t rows,
                          int64_t cols);

// ---- .pcd point clouds --------------------------------------------------------------------------

struct PointCloud {
  std::vector<std::string> fields;  // one per column (a field with COUNT k gives name_0..name_{k-1})
  at::Tensor data;                  // [N, columns] float64
  // [N,3] float64 of the x, y, z columns (trig::Error naming `file` when absent).
  at::Tensor xyz(const std::string& file = "") const;
};
// PCD v0.7 with an ASCII header; DATA ascii or binary (binary_compressed is an error). Sizes and
// types come from the header; POINTS must equal WIDTH·HEIGHT; binary data must hold POINTS records
// (trailing bytes are ignored, as nuPlan's reader does); ascii data exactly POINTS lines.
PointCloud read_pcd(const std::filesystem::path& path);

// ---- undistortion -------------------------------------------------------------------------------

// OpenCV's distortion model (k1 k2 p1 p2 k3) applied to normalised coordinates.
Eigen::Vector2d distort_normalized(const Eigen::Vector2d& xy, const Eigen::Matrix<double, 5, 1>& d);
// Inverse of distort_normalized by OpenCV's fixed-point iteration (undistortPoints).
Eigen::Vector2d undistort_normalized(const Eigen::Vector2d& xy_distorted, const Eigen::Matrix<double, 5, 1>& d,
                                     int iterations = 5);

struct Undistortion {
  Eigen::Matrix3d K_in, K_out;  // of the distorted input and of the undistorted output image
  Eigen::Matrix<double, 5, 1> distortion = Eigen::Matrix<double, 5, 1>::Zero();
  int64_t in_width = 0, in_height = 0, out_width = 0, out_height = 0;
  bool identity = true;  // no remapping needed
};
// mode "crop": K of cv::getOptimalNewCameraMatrix(K, D, size, alpha = 0) and its valid-pixel ROI, computed as
// OpenCV 4.6 does (9x9 grid, 5 undistortPoints iterations; checked against it to 1e-4 px)
// (DVGT); "keep_k": same K and size; "none": requires all-zero coefficients.
Undistortion make_undistortion(const Eigen::Matrix3d& K, const Eigen::Matrix<double, 5, 1>& distortion, int64_t width,
                               int64_t height, const std::string& mode);
// [3,H,W] float (H,W = in size) -> [3,out_height,out_width], bilinear (cv::remap); the remap tables
// are cached for the last few calibrations used.
at::Tensor undistort_image(const at::Tensor& image, const Undistortion& u, const std::string& file = "");

// ---- scenes ---------------------------------------------------------------------------------------

class OpenSceneScene : public GridScene {
 public:
  const SceneInfo& info() const override { return info_; }
  at::Tensor image(size_t frame, size_t camera) const override;
  at::Tensor depth(size_t frame, size_t camera) const override;

  const Undistortion& undistortion(size_t camera) const { return undistort_.at(camera); }
  const Eigen::Matrix4d& cam_from_lidar(size_t frame, size_t camera) const;
  // This frame's ego_from_lidar · lidar_from_cam (CameraInfo holds frame 0's).
  const Eigen::Matrix4d& ego_from_cam_at(size_t frame, size_t camera) const;
  const std::filesystem::path& lidar_path(size_t frame) const { return frames_.at(frame).lidar; }
  const std::filesystem::path& image_path(size_t frame, size_t camera) const { return frames_.at(frame).images.at(camera); }
  const std::string& frame_token(size_t frame) const { return frames_.at(frame).token; }
  const std::string& log_name() const { return log_name_; }

 protected:
  at::Tensor image_on_grid(size_t frame, size_t camera, int64_t width, int64_t height, bool reduced_decode) const override;
  at::Tensor depth_on_grid(size_t frame, size_t camera, int64_t width, int64_t height) const override;

 private:
  friend std::vector<std::shared_ptr<OpenSceneScene>> open_openscene(const ReaderOptions& options);
  struct Frame {
    std::string token;
    std::filesystem::path lidar;
    std::vector<std::filesystem::path> images;
    std::vector<Eigen::Matrix4d> cam_from_lidar, ego_from_cam;
  };
  // The lidar points of the frame read last (the 8 cameras of a frame share one .pcd).
  at::Tensor lidar_points(size_t frame) const;

  SceneInfo info_;
  std::string log_name_;
  std::vector<Undistortion> undistort_;
  std::vector<Frame> frames_;
  mutable std::mutex cloud_mutex_;
  mutable size_t cloud_frame_ = static_cast<size_t>(-1);
  mutable at::Tensor cloud_xyz_;
};

// Opens the scenes of every log pickle selected by `options` (logs sorted by file name).
std::vector<std::shared_ptr<OpenSceneScene>> open_openscene(const ReaderOptions& options);

}  // namespace trig::data
