#include "trig/geometry/odometry_drift.h"

#include <Eigen/Geometry>

#include <cmath>
#include <cstdlib>
#include <random>

#include "trig/core/error.h"
#include "trig/geometry/transform.h"

namespace trig::geometry {
namespace {

// Two independent fair signs from the seed (std::mt19937_64 is specified exactly by the standard, so
// a seed gives the same drift on every platform).
std::pair<double, double> signs_of(uint64_t seed) {
  std::mt19937_64 rng(seed);
  const uint64_t a = rng(), b = rng();
  return {(a >> 63) ? -1.0 : 1.0, (b >> 63) ? -1.0 : 1.0};
}

}  // namespace

double OdometryDrift::scale_sign() const { return signs_of(seed).first; }
double OdometryDrift::heading_sign() const { return signs_of(seed).second; }

OdometryDrift parse_odometry_drift(const std::string& text, const std::string& option) {
  const auto comma = text.find(',');
  TRIG_CHECK(comma != std::string::npos && text.find(',', comma + 1) == std::string::npos, "", option,
             "expected PCT,DEG (translation drift in % of distance, heading drift in degrees per 100 m), got '", text, "'");
  auto number = [&](const std::string& part, const char* what) {
    char* end = nullptr;
    const double v = std::strtod(part.c_str(), &end);
    TRIG_CHECK(!part.empty() && end == part.c_str() + part.size() && std::isfinite(v), "", option, what, " '", part,
               "' is not a number (expected PCT,DEG, e.g. 5,0.25)");
    TRIG_CHECK(v >= 0, "", option, what, " must be >= 0 (the sign of the drift is not known in advance), got ", v);
    return v;
  };
  OdometryDrift d;
  d.scale_pct = number(text.substr(0, comma), "the translation drift");
  d.heading_deg_per_100m = number(text.substr(comma + 1), "the heading drift");
  TRIG_CHECK(d.scale_pct < 100, "", option, "a translation drift of ", d.scale_pct, " % is not odometry");
  return d;
}

Eigen::Matrix4d drift_step(const Eigen::Matrix4d& prev_from_cur, const OdometryDrift& drift) {
  if (drift.exact()) return prev_from_cur;
  const double scale = 1.0 + drift.scale_sign() * drift.scale_pct / 100.0;
  const double yaw_per_m = drift.heading_sign() * drift.heading_deg_per_100m / 100.0 * M_PI / 180.0;
  Eigen::Matrix4d step = prev_from_cur;
  const double length = step.topRightCorner<3, 1>().norm();
  step.topRightCorner<3, 1>() *= scale;
  Eigen::Matrix4d yaw = Eigen::Matrix4d::Identity();
  yaw.topLeftCorner<3, 3>() = Eigen::AngleAxisd(yaw_per_m * length, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return step * yaw;
}

std::vector<Eigen::Matrix4d> drift_odometry(const std::vector<Eigen::Matrix4d>& world_from_ego, const OdometryDrift& drift) {
  if (world_from_ego.empty() || drift.exact()) return world_from_ego;
  std::vector<Eigen::Matrix4d> out{world_from_ego.front()};
  out.reserve(world_from_ego.size());
  for (size_t k = 1; k < world_from_ego.size(); ++k)
    out.push_back(out.back() * drift_step(invert_rigid(world_from_ego[k - 1]) * world_from_ego[k], drift));
  return out;
}

at::Tensor drift_cam_from_ref(const at::Tensor& cam_from_ref, const at::Tensor& ego_from_cam0, const OdometryDrift& drift) {
  TRIG_CHECK(cam_from_ref.dim() == 4 && cam_from_ref.size(-1) == 4 && cam_from_ref.size(-2) == 4, "", "cam_from_ref",
             "expected [T,C,4,4], got ", cam_from_ref.sizes());
  if (drift.exact()) return cam_from_ref;
  const int64_t T = cam_from_ref.size(0);
  const auto ref_from_cam = invert_rigid(cam_from_ref.to(at::kDouble));  // [T,C,4,4]
  const Eigen::Matrix4d cam0_from_ego = invert_rigid(to_matrix4d(ego_from_cam0.to(at::kDouble)));
  std::vector<Eigen::Matrix4d> ego;
  for (int64_t t = 0; t < T; ++t) ego.push_back(to_matrix4d(ref_from_cam[t][0]) * cam0_from_ego);
  const auto drifted = drift_odometry(ego, drift);
  std::vector<at::Tensor> moved;
  for (int64_t t = 0; t < T; ++t) moved.push_back(to_tensor(Eigen::Matrix4d(drifted[t] * invert_rigid(ego[t]))));
  const auto correction = at::stack(moved).unsqueeze(1);  // [T,1,4,4]
  return invert_rigid(at::matmul(correction, ref_from_cam)).to(cam_from_ref.scalar_type());
}

}  // namespace trig::geometry
