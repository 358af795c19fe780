#pragma once
// Odometry that drifts as a vehicle's does (docs/streaming.md, "Drifting odometry"): wheel odometry
// over-/under-reads distance by a few per cent and its heading wanders by a fraction of a degree per
// 100 m. The model here is that bias, deterministic given a seed:
//  - every relative motion between consecutive poses has its translation scaled by (1 + σ_s·p/100),
//  - and is followed by a yaw about the ego's up axis (+z of the FLU ego frame) of σ_h·h/100 × its
//    ground-truth length in metres (h in degrees per 100 m),
// with the signs σ_s, σ_h ∈ {−1, +1} drawn from the seed (over- or under-reading, left or right).
// The first pose is kept. On a straight line the KITTI RPE of the drifted odometry is then p % in
// translation (h = 0) and h °/100 m in rotation, exactly (OdometryDrift tests: closed forms on a
// line and on a circle).

#include <ATen/ATen.h>
#include <Eigen/Core>

#include <cstdint>
#include <string>
#include <vector>

namespace trig::geometry {

struct OdometryDrift {
  double scale_pct = 0;             // translation scale bias, % of distance (>= 0)
  double heading_deg_per_100m = 0;  // heading drift, degrees per 100 m (>= 0)
  uint64_t seed = 0;                // picks the signs of both
  bool exact() const { return scale_pct == 0 && heading_deg_per_100m == 0; }
  // The signs the seed picks (+1 or −1).
  double scale_sign() const;
  double heading_sign() const;
};

// "PCT,DEG" (e.g. "5,0.25") -> the drift; a trig::Error naming `option` for a malformed or negative value.
OdometryDrift parse_odometry_drift(const std::string& text, const std::string& option = "--odometry-drift");

// One relative motion prev_from_cur (FLU ego frames) as the drifting odometry measures it.
Eigen::Matrix4d drift_step(const Eigen::Matrix4d& prev_from_cur, const OdometryDrift& drift);

// world_from_ego poses in time order (FLU ego frames) -> the odometry that drifted from them.
std::vector<Eigen::Matrix4d> drift_odometry(const std::vector<Eigen::Matrix4d>& world_from_ego, const OdometryDrift& drift);

// The drift as an augmentation of a clip's trajectory prior (train.prior_drift, docs/learning.md):
// cam_from_ref [T,C,4,4] float64 (reference = camera 0 at t = 0; views of timestamp t at its ego pose)
// and ego_from_cam0 [4,4] -> the same views as a drifting odometry would have placed them. The ego
// poses ref_from_ego[t] = ref_from_cam[t][0] · cam0_from_ego drift as drift_odometry has it, and every
// view of timestamp t moves with its ego: ref_from_cam'[t][c] = ref_from_ego'[t] · ego_from_ref[t] ·
// ref_from_cam[t][c]. Timestamp 0, so the rig and its scale, is unchanged.
at::Tensor drift_cam_from_ref(const at::Tensor& cam_from_ref, const at::Tensor& ego_from_cam0, const OdometryDrift& drift);

}  // namespace trig::geometry
