// trig_infer --scene end to end on a synthetic scene with the tiny model (random weights: the test
// checks the files, shapes and parse-backs, not the accuracy).

#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/data/synth.h"
#include "trig/io/geometry_files.h"
#include "trig/io/image.h"
#include "trig/io/safetensors.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

#ifdef TRIG_TOOLS_DIR
namespace trig::data {
namespace {
int run(const std::string& args, const std::filesystem::path& log) {
  const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/trig_infer " + args + " --log-level warn > " + log.string() + " 2>&1";
  return std::system(cmd.c_str());
}
}  // namespace

TEST(Infer, SceneModeWritesEveryOutputWithTheRightShapes) {
  test::ScratchDir dir;
  SynthOptions so;
  so.scenes = 1;
  so.frames = 4;
  so.cameras = 2;
  so.width = 160;
  so.height = 90;
  const auto scenes = write_synthetic_scenes(dir / "synthetic", so, 2);
  ASSERT_EQ(scenes.size(), 1u);
  const std::string config = (test::source_dir() / "configs/model/tiny.yaml").string();
  model::TrigModel tiny(read_options<model::ModelOptions>(Config::load(config), "model"));
  model::save_weights(dir / "tiny.safetensors", *tiny);
  const auto out = dir / "out";
  const std::string base = "--config " + config + " --checkpoint " + (dir / "tiny.safetensors").string() + " --scene " +
                           scenes[0].string() + " --output " + out.string() + " --frames 2 --height 56 --width 112";
  ASSERT_EQ(run(base + " --colmap --voxel 0.05", dir / "log.txt"), 0) << test::read_bytes(dir / "log.txt");
  const auto scene_out = out / scenes[0].filename();
  for (int k = 0; k < 2; ++k) {
    const auto p = io::SafetensorsFile::open(scene_out / ("clip_" + std::to_string(k) + ".safetensors"));
    EXPECT_EQ(p.tensor("depth").sizes(), (at::IntArrayRef{2, 2, 56, 112}));
    EXPECT_EQ(p.tensor("points").sizes(), (at::IntArrayRef{2, 2, 56, 112, 3}));
    EXPECT_EQ(p.tensor("cam_from_ref").sizes(), (at::IntArrayRef{2, 2, 4, 4}));
    EXPECT_EQ(p.tensor("depth_conf").sizes(), (at::IntArrayRef{2, 2, 56, 112}));
    EXPECT_TRUE(at::equal(p.tensor("frame_index"), at::tensor({2 * k, 2 * k + 1}, at::kLong)));
    const auto cloud = io::read_ply(scene_out / ("clip_" + std::to_string(k) + ".ply"));
    EXPECT_GT(cloud.points.size(0), 0);
    EXPECT_LE(cloud.points.size(0), 2 * 2 * 56 * 112 / 2 + 1);  // the upper half by confidence, then voxels
    const auto colmap = io::read_colmap_text(scene_out / "colmap" / ("clip_" + std::to_string(k)));
    EXPECT_EQ(colmap.cameras.size(), 4u);
    EXPECT_EQ(colmap.images.size(), 4u);
    EXPECT_EQ(colmap.points.size(0), cloud.points.size(0));
    EXPECT_TRUE(at::allclose(colmap.points, cloud.points, 1e-5, 1e-5));
    EXPECT_EQ(io::read_tum_trajectory(scene_out / ("clip_" + std::to_string(k) + "_CAM_00.tum")).size(), 2u);
  }
  EXPECT_EQ(io::read_depth_png(scene_out / "depth/CAM_00/000003.png").sizes(), (at::IntArrayRef{56, 112}));
  EXPECT_EQ(io::read_image_rgb(scene_out / "depth/CAM_00/000003_color.png").sizes(), (at::IntArrayRef{3, 56, 112}));

  // Clear errors: a missing checkpoint, weights of another configuration, an unreadable image.
  EXPECT_NE(run("--config " + config + " --checkpoint " + (dir / "none.safetensors").string() + " --scene " +
                    scenes[0].string() + " --output " + out.string(),
                dir / "e1.txt"),
            0);
  EXPECT_NE(test::read_bytes(dir / "e1.txt").find("none.safetensors"), std::string::npos) << test::read_bytes(dir / "e1.txt");
  EXPECT_NE(run(base + " --set model.depth=3 --set model.rig_layers=[0,2] --set model.dpt.layers=[0,1,2,2]", dir / "e2.txt"), 0);
  EXPECT_NE(test::read_bytes(dir / "e2.txt").find("weights do not match the model"), std::string::npos)
      << test::read_bytes(dir / "e2.txt");
  test::write_bytes(scenes[0] / "images/CAM_00/000001.png", "not an image");
  EXPECT_NE(run(base, dir / "e3.txt"), 0);
  EXPECT_NE(test::read_bytes(dir / "e3.txt").find("000001.png"), std::string::npos) << test::read_bytes(dir / "e3.txt");
}
}  // namespace trig::data
#endif
