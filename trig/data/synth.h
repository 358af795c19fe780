#pragma once
// Procedural driving scenes and a CPU ray caster for them (DESIGN §5.7), written in the prepared
// format (§5.6) by trig_synth.
//
// World: z up, metres. A flat ground plane (z = 0) textured procedurally from world x,y — road with
// lane markings, optional parking strips, kerbs, paved sidewalks, grass/dirt lots — plus yawed boxes
// (buildings, car bodies and cabins, street furniture, lamp arms) and vertical capped cylinders
// (poles, tree trunks and canopies). Everything is static, so every view of a scene is geometrically
// consistent. Lambert shading with sun shadows, distance fog and a sky with clouds.
//
// Ego: FLU (x forward, y left, z up) at ground level, driving a smooth curved path (heading = a sum of
// two sinusoids in arc length, curvature ≤ 0.02 /m) at a speed in [min_speed, max_speed] m/s (a slow
// sinusoidal variation around a per-scene mean), frames at `fps`. The road follows the path; the ego
// drives in one of the right-hand lanes.
//
// Rig: C level cameras (OpenCV axes) around the ego at ~1.5 m. C = 6 is the nuScenes rig in DESIGN
// §4.2's order: CAM_FRONT (yaw 0), CAM_FRONT_RIGHT (−55°), CAM_FRONT_LEFT (+55°), CAM_BACK (180°),
// CAM_BACK_RIGHT (−110°), CAM_BACK_LEFT (+110°); other C spread yaw = −360°·c/C (clockwise from the
// front), named CAM_00 … . Pinhole K: fx = fy = (W/2)/tan(hfov/2), cx = W/2, cy = H/2, with
// trig/geometry/camera.h's pixel convention (pixel (u,v) is the ray through ((u−cx)/fx, (v−cy)/fy, 1),
// no +0.5).
//
// Depth is exact camera z of the nearest hit (float32), 0 for sky and for hits beyond max_depth.
// Determinism: every random choice is drawn up front from std::mt19937_64 (portable sequence), mapped
// to doubles without <random> distributions; rendering uses no RNG (textures are integer hashes of
// world coordinates), each pixel is computed independently, so the output does not depend on the
// thread count and the same options give byte-identical files.

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "trig/data/scene.h"

namespace trig::data {

struct SynthOptions {
  int64_t scenes = 2;       // scenes written by write_synthetic_scenes
  int64_t first_scene = 0;  // index of the first scene (scenes are independent: shards may be made apart)
  int64_t frames = 16;
  int64_t cameras = 6;
  int64_t width = 518, height = 294;  // the model input size (DESIGN §5.4)
  int64_t seed = 0;                   // >= 0
  double fps = 2.0;
  double min_speed = 5.0, max_speed = 15.0;  // m/s
  double hfov_deg = 70.0;                    // horizontal field of view of every camera
  double max_depth = 150.0;                  // camera z beyond which depth is 0 (<= 255, the PNG range)
  bool rig_jitter = true;                    // per-scene mounting perturbation (±1.5° yaw/pitch, ±3 cm)
  bool shadows = true;
  std::string image_format = "png";  // png (lossless, the default) | jpg

  template <class V>
  void visit(V&& v) {
    v("scenes", scenes);
    v("first_scene", first_scene);
    v("frames", frames);
    v("cameras", cameras);
    v("width", width);
    v("height", height);
    v("seed", seed);
    v("fps", fps);
    v("min_speed", min_speed);
    v("max_speed", max_speed);
    v("hfov_deg", hfov_deg);
    v("max_depth", max_depth);
    v("rig_jitter", rig_jitter);
    v("shadows", shadows);
    v("image_format", image_format);
  }
  // trig::Error naming the field for out-of-range values.
  void check() const;
};

// What a primitive looks like (its texture); geometry does not depend on it.
enum class SynthMaterial : int { kPlain, kBuilding, kCarBody, kCarCabin, kMetal, kTrunk, kCanopy };

// A box yawed about world z: footprint centre, local x along `yaw`, z in [base, base + height].
struct SynthBox {
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double yaw = 0;
  double half_length = 0.5, half_width = 0.5;
  double base = 0, height = 1;
  Eigen::Vector3d albedo{0.5, 0.5, 0.5};  // linear-ish RGB in [0,1]
  SynthMaterial material = SynthMaterial::kPlain;
  uint64_t variant = 0;  // per-object texture parameters (window grid, …)
};

// A vertical cylinder with both caps, z in [base, base + height].
struct SynthCylinder {
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double radius = 0.2;
  double base = 0, height = 1;
  Eigen::Vector3d albedo{0.5, 0.5, 0.5};
  SynthMaterial material = SynthMaterial::kPlain;
  uint64_t variant = 0;
};

// The road: a centre polyline sampled every `path_step` metres of arc length (the ego's path) and a
// cross-section in road lateral coordinates d (metres, left positive, 0 = road centre line).
// An empty path means no road (the ground is all lot).
struct SynthRoad {
  std::vector<Eigen::Vector2d> path;  // world xy of the ego path, path[i] at arc length path_start + i·path_step
  double path_start = 0, path_step = 1;
  double path_offset = -1.75;  // road lateral coordinate d of the path (the ego lane's centre)
  int64_t lanes_per_side = 1;
  double lane_width = 3.5, parking_width = 0, kerb_width = 0.3, pavement_width = 3;
  double half_width() const { return static_cast<double>(lanes_per_side) * lane_width; }  // lanes only
  double outer() const { return half_width() + parking_width + kerb_width + pavement_width; }
};

class SynthWorld {
 public:
  std::vector<SynthBox> boxes;
  std::vector<SynthCylinder> cylinders;
  SynthRoad road;
  Eigen::Vector3d sun_direction{0.3, 0.4, 0.866};  // unit, towards the sun
  double fog_distance = 320;                        // metres (colour only)
  uint64_t texture_seed = 0;

  // (Re)builds the road raster and the object grid; call after editing, before render_view.
  void build();
  bool built() const { return index_ != nullptr; }
  // Road coordinates (along = path arc length, lateral d) of a ground point within the road's
  // cross-section band (|d| <= outer() + 1); false elsewhere (lots) or when there is no road.
  bool road_coordinates(const Eigen::Vector2d& xy, double& along, double& lateral) const;

  struct Index;  // acceleration structures (synth.cpp)
  const Index* index() const { return index_.get(); }

 private:
  std::shared_ptr<const Index> index_;
};

struct RenderOptions {
  double max_depth = 150;
  bool shadows = true;
  int threads = 0;  // 0 = at::get_num_threads()
};

struct RenderedView {
  at::Tensor image;  // [3,H,W] uint8 RGB
  at::Tensor depth;  // [H,W] float32 metres, camera z; 0 = sky / beyond max_depth
};

// Casts one ray per pixel of `camera` (its width, height and K) placed at world_from_cam.
RenderedView render_view(const SynthWorld& world, const CameraInfo& camera, const Eigen::Matrix4d& world_from_cam,
                         const RenderOptions& options = {});

// A generated scene: info holds cameras and per-frame timestamps and world_from_ego (the file-name
// lists are empty); `world` is built.
struct SynthScene {
  SceneInfo info;
  SynthWorld world;
  std::vector<double> speeds;  // m/s at each frame
};

// The camera rig for `options` (no jitter): names, sizes, K, ego_from_cam.
std::vector<CameraInfo> synth_rig(const SynthOptions& options);
// Scene `scene_index` of the set defined by options (seed, sizes, …); deterministic.
SynthScene generate_scene(const SynthOptions& options, int64_t scene_index);
// All cameras of one frame.
std::vector<RenderedView> render_frame(const SynthScene& scene, int64_t frame, const RenderOptions& options = {});
// The folder name of a scene: "synth-s<seed>-<index, 4 digits>".
std::string synth_scene_name(const SynthOptions& options, int64_t scene_index);

// Writes scenes first_scene … first_scene + scenes − 1 under `dir` (one folder each) through
// PreparedSceneWriter, logging progress per scene; returns the scene folders. `threads` as in
// RenderOptions.
std::vector<std::filesystem::path> write_synthetic_scenes(const std::filesystem::path& dir, const SynthOptions& options,
                                                          int threads = 0);

// A contact sheet: the views side by side with their depth (inverse-depth "turbo" colours, black = 0)
// in a row beneath, box-downscaled by an integer factor so that the width is <= max_width.
// Returns [3,H',W'] uint8.
at::Tensor contact_sheet(const std::vector<RenderedView>& views, double max_depth = 150, int64_t max_width = 1600);

}  // namespace trig::data
