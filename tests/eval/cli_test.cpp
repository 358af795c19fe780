// trig_eval --predictions end to end: ground-truth predictions written in the DESIGN §7 format score
// perfectly, and every report file is written.

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cstdlib>

#include "tests/support/shared_data.h"
#include "trig/data/prepared.h"
#include "trig/data/sampler.h"
#include "trig/data/synth.h"
#include "trig/eval/protocol.h"
#include "trig/geometry/camera.h"
#include "trig/geometry/transform.h"

#ifdef TRIG_TOOLS_DIR
namespace trig::eval {

TEST(EvalTool, GroundTruthPredictionsScorePerfectlyAndReportsAreWritten) {
  test::ScratchDir dir;
  data::SynthOptions so;
  so.scenes = 1;
  so.frames = 4;
  so.cameras = 2;
  so.width = 112;
  so.height = 56;
  const auto scenes = data::write_synthetic_scenes(dir / "data", so, 2);
  const auto scene = data::PreparedScene::open(scenes[0]);
  data::ClipOptions co;
  co.frames = 4;
  data::ResizeOptions ro;
  ro.width = 112;
  ro.height = 56;
  const auto ref = data::enumerate_clips({scene}, co)[0];
  const auto clip = data::load_clip(*scene, ref, ro);
  ClipPrediction p;
  p.frame_index = at::tensor(ref.frames, at::kLong);
  p.depth = clip.depth;
  p.cam_from_ref = data::cam_from_ref(clip).to(at::kFloat);
  p.points = geometry::points_in_ref_from_depth(clip.depth.to(at::kDouble), clip.intrinsics,
                                                geometry::invert_rigid(data::cam_from_ref(clip)))
                 .to(at::kFloat);
  infer::write_prediction(dir / "pred" / scene->info().scene / "clip_0.safetensors", p);
  const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/trig_eval --predictions " + (dir / "pred").string() +
                          " --data-root " + (dir / "data").string() + " --output " + (dir / "out").string() +
                          " --log-level warn > " + (dir / "log.txt").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << test::read_bytes(dir / "log.txt");
  const auto results = nlohmann::json::parse(test::read_bytes(dir / "out" / "results.json"));
  const auto& m = results["benchmarks"][0]["metrics"];
  EXPECT_NEAR(m["acc"].get<double>(), 0.0, 1e-4);
  EXPECT_NEAR(m["comp"].get<double>(), 0.0, 1e-4);
  EXPECT_NEAR(m["abs_rel"].get<double>(), 0.0, 1e-5);
  EXPECT_NEAR(m["delta_1.25"].get<double>(), 1.0, 1e-9);
  EXPECT_NEAR(m["auc@30"].get<double>(), 100.0, 1e-9);
  for (const char* f : {"results.csv", "results.md", "scenes.csv", "clips.csv", "pose_accuracy.png"}) {
    EXPECT_TRUE(std::filesystem::exists(dir / "out" / f)) << f;
  }
  EXPECT_NE(test::read_bytes(dir / "out" / "results.md").find("| Method |"), std::string::npos);
  // Synthetic scenes have exact depth, not LiDAR: the report says which ground truth it scored.
  const auto md = test::read_bytes(dir / "out" / "results.md");
  EXPECT_NE(md.find("exact rendered depth"), std::string::npos) << md;
  EXPECT_EQ(md.find("LiDAR"), std::string::npos) << md;
  EXPECT_EQ(results["note"].get<std::string>(), "Ground truth: exact rendered depth (synthetic scenes).");
  // A predictions folder that is not one gives one clear error line and a non-zero exit.
  const std::string bad = std::string(TRIG_TOOLS_DIR) + "/trig_eval --predictions " + (dir / "nowhere").string() +
                          " --data-root " + (dir / "data").string() + " --output " + (dir / "out2").string() +
                          " > " + (dir / "bad.txt").string() + " 2>&1";
  EXPECT_NE(std::system(bad.c_str()), 0);
  EXPECT_NE(test::read_bytes(dir / "bad.txt").find("nowhere"), std::string::npos) << test::read_bytes(dir / "bad.txt");
}

}  // namespace trig::eval
#endif
