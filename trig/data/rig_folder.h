#pragma once
// A user's own rig without converting to the prepared format: a folder of images per camera plus a
// small YAML (rig.yaml) with the intrinsics, ego_from_cam and optional ego poses.
//
//   my_drive/
//     rig.yaml
//     images/CAM_FRONT/0000.jpg 0001.jpg ...     (sorted by name; frame k = the k-th file of every camera)
//     images/CAM_LEFT/0000.jpg ...
//
//   rig.yaml:
//     dataset: mine
//     scene: my_drive
//     fps: 2.0                       # timestamps when frames are not given
//     cameras:
//       - name: CAM_FRONT
//         K: [[1266.4, 0, 816.3], [0, 1266.4, 491.5], [0, 0, 1]]
//         ego_from_cam: [[0, 0, 1, 1.7], [-1, 0, 0, 0], [0, -1, 0, 1.5], [0, 0, 0, 1]]
//     frames:                        # optional: one entry per frame (ego poses; metric output)
//       - {timestamp_us: 0, world_from_ego: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}
// Strict like every config: unknown keys, wrong shapes, non-rigid poses and missing images are errors
// naming the file and the field.

#include <filesystem>
#include <memory>

#include "trig/data/prepared.h"

namespace trig::data {

struct RigFolderScene {
  std::shared_ptr<PreparedScene> scene;
  bool has_poses = false;  // false: frames got identity poses; use no prior (normalised output)
};

RigFolderScene open_rig_folder(const std::filesystem::path& dir);

}  // namespace trig::data
