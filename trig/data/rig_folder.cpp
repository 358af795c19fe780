#include "trig/data/rig_folder.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <optional>

#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/geometry/transform.h"
#include "trig/io/image.h"

namespace fs = std::filesystem;

namespace trig::data {
namespace {

struct RigCamera {
  std::string name;
  std::vector<std::vector<double>> K;
  std::vector<std::vector<double>> ego_from_cam;
  template <class V>
  void visit(V&& v) {
    v("name", name);
    v("K", K);
    v("ego_from_cam", ego_from_cam);
  }
};

struct RigFrame {
  int64_t timestamp_us = 0;
  std::vector<std::vector<double>> world_from_ego;
  template <class V>
  void visit(V&& v) {
    v("timestamp_us", timestamp_us);
    v("world_from_ego", world_from_ego);
  }
};

struct RigFile {
  std::string dataset = "custom";
  std::string scene;
  double fps = 2.0;
  std::vector<RigCamera> cameras;
  std::vector<RigFrame> frames;
  template <class V>
  void visit(V&& v) {
    v("dataset", dataset);
    v("scene", scene);
    v("fps", fps);
    v("cameras", cameras);
    v("frames", frames);
  }
};

template <int R>
Eigen::Matrix<double, R, R> square(const std::vector<std::vector<double>>& rows, const std::string& file,
                                   const std::string& field) {
  TRIG_CHECK(static_cast<int>(rows.size()) == R, file, field, "expected a ", R, "x", R, " matrix");
  Eigen::Matrix<double, R, R> m;
  for (int i = 0; i < R; ++i) {
    TRIG_CHECK(static_cast<int>(rows[i].size()) == R, file, field, "row ", i, " must have ", R, " numbers");
    for (int j = 0; j < R; ++j) {
      TRIG_CHECK(std::isfinite(rows[i][j]), file, field, "entry (", i, ",", j, ") is not finite");
      m(i, j) = rows[i][j];
    }
  }
  return m;
}

// The integer a file name's stem spells (a timestamp such as nuScenes' or a frame number), if it is
// all digits.
std::optional<int64_t> stem_number(const std::string& path) {
  const auto stem = fs::path(path).stem().string();
  if (stem.empty() || stem.size() > 18 || !std::all_of(stem.begin(), stem.end(), [](char ch) { return ch >= '0' && ch <= '9'; }))
    return std::nullopt;
  return std::stoll(stem);
}

// Cameras with unequal image counts: paired by the timestamps their names carry. Camera 0's images
// are the frames; each other camera contributes its image nearest in time, within half camera 0's
// median interval (a camera that fired at other times, or missed a frame, leaves that frame out).
// Without numeric names there is nothing to pair by: an error naming every camera and its count.
std::vector<std::vector<std::string>> pair_by_timestamp(const std::vector<std::vector<std::string>>& files,
                                                        const std::vector<CameraInfo>& cameras, const std::string& file) {
  std::vector<std::vector<int64_t>> stamps(files.size());
  bool numeric = true;
  for (size_t c = 0; c < files.size() && numeric; ++c)
    for (const auto& f : files[c]) {
      const auto n = stem_number(f);
      if (!n) {
        numeric = false;
        break;
      }
      stamps[c].push_back(*n);
    }
  std::string counts;
  for (size_t c = 0; c < files.size(); ++c)
    counts += (c ? ", " : "") + cameras[c].name + ": " + std::to_string(files[c].size());
  TRIG_CHECK(numeric, file, "images",
             "the cameras hold unequal image counts (", counts,
             ") and their file names carry no timestamp to pair them by: give every camera the same number of images, "
             "or name each image by its timestamp (digits only)");
  const auto& ref = stamps[0];
  std::vector<int64_t> gaps;
  for (size_t k = 1; k < ref.size(); ++k) gaps.push_back(ref[k] - ref[k - 1]);
  TRIG_CHECK(gaps.empty() || *std::min_element(gaps.begin(), gaps.end()) > 0, file, "images",
             "camera ", cameras[0].name, "'s image names are not increasing timestamps");
  std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
  const int64_t tolerance = gaps.empty() ? 0 : gaps[gaps.size() / 2] / 2;
  std::vector<std::vector<std::string>> out(files.size());
  for (size_t k = 0; k < ref.size(); ++k) {
    std::vector<size_t> pick(files.size(), k);
    bool complete = true;
    for (size_t c = 1; c < files.size() && complete; ++c) {
      const auto& st = stamps[c];
      const auto it = std::lower_bound(st.begin(), st.end(), ref[k]);
      size_t best = st.size();
      for (auto j : {it - st.begin() - 1, it - st.begin()})
        if (j >= 0 && j < static_cast<std::ptrdiff_t>(st.size()) &&
            (best == st.size() || std::llabs(st[j] - ref[k]) < std::llabs(st[best] - ref[k])))
          best = static_cast<size_t>(j);
      complete = best < st.size() && std::llabs(st[best] - ref[k]) <= tolerance;
      pick[c] = best;
    }
    if (!complete) continue;
    for (size_t c = 0; c < files.size(); ++c) out[c].push_back(files[c][pick[c]]);
  }
  TRIG_CHECK(!out[0].empty(), file, "images", "no timestamp of camera ", cameras[0].name,
             " has an image of every camera within half a frame interval (", counts, ")");
  return out;
}

}  // namespace

RigFolderScene open_rig_folder(const fs::path& dir) {
  const auto yaml = dir / "rig.yaml";
  const std::string file = yaml.string();
  const auto rig = read_options<RigFile>(Config::load(file));
  TRIG_CHECK(!rig.cameras.empty(), file, "cameras", "at least one camera is needed");
  TRIG_CHECK(rig.fps > 0, file, "fps", "must be > 0");
  SceneInfo info;
  info.dataset = rig.dataset;
  info.scene = rig.scene.empty() ? dir.filename().string() : rig.scene;
  std::vector<std::vector<std::string>> files;
  for (size_t c = 0; c < rig.cameras.size(); ++c) {
    const auto& rc = rig.cameras[c];
    const std::string field = "cameras[" + std::to_string(c) + "]";
    CameraInfo cam;
    cam.name = rc.name;
    TRIG_CHECK(!cam.name.empty(), file, field + ".name", "a camera needs a name");
    cam.K = square<3>(rc.K, file, field + ".K");
    TRIG_CHECK(cam.K(0, 0) > 0 && cam.K(1, 1) > 0 && cam.K(2, 2) == 1 && cam.K(1, 0) == 0 && cam.K(2, 0) == 0 &&
                   cam.K(2, 1) == 0,
               file, field + ".K", "not a pinhole matrix [[fx,s,cx],[0,fy,cy],[0,0,1]]");
    cam.ego_from_cam = square<4>(rc.ego_from_cam, file, field + ".ego_from_cam");
    TRIG_CHECK(geometry::is_rigid(cam.ego_from_cam), file, field + ".ego_from_cam", "is not a rigid transform");
    const auto folder = dir / "images" / cam.name;
    std::error_code ec;
    TRIG_CHECK(fs::is_directory(folder, ec), file, field, "no image folder ", folder.string());
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(folder)) {
      const auto ext = e.path().extension().string();
      if (e.is_regular_file() && (ext == ".jpg" || ext == ".jpeg" || ext == ".png")) {
        names.push_back("images/" + cam.name + "/" + e.path().filename().string());
      }
    }
    std::sort(names.begin(), names.end());
    TRIG_CHECK(!names.empty(), folder.string(), "", "no .jpg or .png images");
    const auto first = io::read_image_rgb(dir / names[0]);
    cam.height = first.size(1);
    cam.width = first.size(2);
    info.cameras.push_back(cam);
    files.push_back(std::move(names));
  }
  const bool equal = std::all_of(files.begin(), files.end(), [&](const auto& f) { return f.size() == files[0].size(); });
  if (!equal) files = pair_by_timestamp(files, info.cameras, file);
  const size_t n = files[0].size();
  const bool has_poses = !rig.frames.empty();
  if (has_poses) {
    TRIG_CHECK(rig.frames.size() == n, file, "frames", "lists ", rig.frames.size(), " frames but every camera folder holds ",
               n, " images");
  }
  for (size_t k = 0; k < n; ++k) {
    FrameInfo f;
    if (has_poses) {
      const std::string field = "frames[" + std::to_string(k) + "]";
      f.timestamp_us = rig.frames[k].timestamp_us;
      f.world_from_ego = square<4>(rig.frames[k].world_from_ego, file, field + ".world_from_ego");
      TRIG_CHECK(geometry::is_rigid(f.world_from_ego), file, field + ".world_from_ego", "is not a rigid transform");
      if (k > 0) {
        TRIG_CHECK(f.timestamp_us > info.frames.back().timestamp_us, file, field + ".timestamp_us", "timestamps must increase");
      }
    } else {
      f.timestamp_us = static_cast<int64_t>(std::llround(k * 1e6 / rig.fps));
    }
    for (const auto& names : files) f.images.push_back(names[k]);
    info.frames.push_back(std::move(f));
  }
  return {PreparedScene::from_info(dir, std::move(info)), has_poses};
}

}  // namespace trig::data
