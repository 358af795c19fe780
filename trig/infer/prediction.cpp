#include "trig/infer/prediction.h"

#include <sstream>

#include "trig/core/error.h"
#include "trig/io/safetensors.h"

namespace trig::infer {
namespace {

std::string shape_string(const at::Tensor& t) {
  std::ostringstream os;
  os << t.sizes();
  return os.str();
}

}  // namespace

ClipPrediction read_prediction(const std::filesystem::path& file) {
  const auto f = io::SafetensorsFile::open(file);  // trig::Error naming the file when it is not safetensors
  const std::string name = file.string();
  auto need = [&](const char* key) {
    TRIG_CHECK(f.has(key), name, key, "missing tensor (a prediction needs frame_index, depth, points, cam_from_ref)");
    return f.tensor(key);
  };
  ClipPrediction p;
  p.frame_index = need("frame_index");
  p.depth = need("depth");
  p.points = need("points");
  p.cam_from_ref = need("cam_from_ref");
  if (f.has("depth_conf")) p.depth_conf = f.tensor("depth_conf");
  if (f.has("points_conf")) p.points_conf = f.tensor("points_conf");
  TRIG_CHECK(p.frame_index.dim() == 1 && p.frame_index.scalar_type() == at::kLong, name, "frame_index",
             "expected (T) int64, got ", shape_string(p.frame_index), " ", p.frame_index.scalar_type());
  const int64_t t = p.frame_index.size(0);
  TRIG_CHECK(t >= 1, name, "frame_index", "empty clip");
  TRIG_CHECK(p.depth.dim() == 4 && p.depth.size(0) == t, name, "depth", "expected (T,C,H,W) with T = ", t, ", got ",
             shape_string(p.depth));
  TRIG_CHECK(at::isFloatingType(p.depth.scalar_type()), name, "depth", "must be floating point");
  const auto s = p.depth.sizes();
  TRIG_CHECK(p.points.dim() == 5 && p.points.size(0) == s[0] && p.points.size(1) == s[1] && p.points.size(2) == s[2] &&
                 p.points.size(3) == s[3] && p.points.size(4) == 3,
             name, "points", "expected (T,C,H,W,3) = (", s[0], ",", s[1], ",", s[2], ",", s[3], ",3), got ",
             shape_string(p.points));
  TRIG_CHECK(at::isFloatingType(p.points.scalar_type()), name, "points", "must be floating point");
  TRIG_CHECK(p.cam_from_ref.dim() == 4 && p.cam_from_ref.size(0) == s[0] && p.cam_from_ref.size(1) == s[1] &&
                 p.cam_from_ref.size(2) == 4 && p.cam_from_ref.size(3) == 4,
             name, "cam_from_ref", "expected (T,C,4,4) = (", s[0], ",", s[1], ",4,4), got ", shape_string(p.cam_from_ref));
  TRIG_CHECK(at::isFloatingType(p.cam_from_ref.scalar_type()), name, "cam_from_ref", "must be floating point");
  for (const auto* conf : {&p.depth_conf, &p.points_conf}) {
    if (conf->defined())
      TRIG_CHECK(conf->sizes() == p.depth.sizes(), name, conf == &p.depth_conf ? "depth_conf" : "points_conf",
                 "expected (T,C,H,W), got ", shape_string(*conf));
  }
  return p;
}

void write_prediction(const std::filesystem::path& file, const ClipPrediction& p) {
  io::NamedTensors out{{"frame_index", p.frame_index.to(at::kLong)},
                       {"depth", p.depth.to(at::kFloat)},
                       {"points", p.points.to(at::kFloat)},
                       {"cam_from_ref", p.cam_from_ref.to(at::kFloat)}};
  if (p.depth_conf.defined()) out.emplace_back("depth_conf", p.depth_conf.to(at::kFloat));
  if (p.points_conf.defined()) out.emplace_back("points_conf", p.points_conf.to(at::kFloat));
  std::filesystem::create_directories(file.parent_path());
  io::save_safetensors(file, out, {{"format", "trig-predictions"}});
}

}  // namespace trig::infer
