// trig_prepare end to end: a dataset's scenes become prepared scenes at 960 px wide with K scaled,
// depth resized by nearest-valid, readable by the prepared reader.

#include <gtest/gtest.h>

#include <cstdlib>

#include "tests/support/model_view_check.h"
#include "tests/support/shared_data.h"
#include "trig/data/prepared.h"
#include "trig/data/synth.h"
#include "trig/data/transforms.h"

#ifdef TRIG_TOOLS_DIR
namespace trig::data {
namespace {
int prepare(const std::string& args, const std::filesystem::path& log) {
  const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/trig_prepare " + args + " --log-level warn > " + log.string() + " 2>&1";
  return std::system(cmd.c_str());
}
}  // namespace

TEST(PrepareTool, ConvertsScenesAndScalesIntrinsics) {
  test::ScratchDir dir;
  SynthOptions so;
  so.scenes = 1;
  so.frames = 2;
  so.cameras = 2;
  so.width = 320;
  so.height = 180;
  const auto src = write_synthetic_scenes(dir / "src", so, 2);
  ASSERT_EQ(prepare("--dataset prepared --root " + (dir / "src").string() + " --output " + (dir / "out").string() +
                        " --format png",
                    dir / "log.txt"),
            0)
      << test::read_bytes(dir / "log.txt");
  const auto original = PreparedScene::open(src[0]);
  const auto converted = PreparedScene::open(dir / "out" / original->info().scene);
  const auto& a = original->info().cameras[1];
  const auto& b = converted->info().cameras[1];
  EXPECT_EQ(b.width, 960);
  EXPECT_EQ(b.height, 540);
  EXPECT_TRUE(b.K.isApprox(scale_intrinsics(a.K, 320, 180, 960, 540), 1e-12));
  EXPECT_TRUE(b.ego_from_cam.isApprox(a.ego_from_cam, 1e-15));
  EXPECT_TRUE(converted->info().frames[1].world_from_ego.isApprox(original->info().frames[1].world_from_ego, 1e-15));
  EXPECT_EQ(converted->image(1, 1).sizes(), (at::IntArrayRef{3, 540, 960}));
  const auto d0 = original->depth(0, 0), d1 = converted->depth(0, 0);
  // Upsampled by 3 with nearest-valid: every converted value is an original value (up to 1/256 m).
  EXPECT_NEAR(d1[300][480].item<float>(), d0[100][160].item<float>(), 1.0 / 256);
  EXPECT_NE(prepare("--dataset nuscenes --root " + (dir / "nowhere").string() + " --output " + (dir / "x").string(),
                    dir / "err.txt"),
            0);
  EXPECT_NE(test::read_bytes(dir / "err.txt").find("nowhere"), std::string::npos) << test::read_bytes(dir / "err.txt");
}

TEST(DataPrepareTool, ConvertsTheDdadFixture) {
  TRIG_REQUIRE_SHARED(root, "fixtures/ddad/dgp/tests/data/dgp/test_scene");
  test::ScratchDir dir;
  ASSERT_EQ(prepare("--dataset ddad --root " + root.string() + " --output " + (dir / "out").string() +
                        " --reader-option frame_step=1 --reader-option missing_cameras=skip_scene",
                    dir / "log.txt"),
            0)
      << test::read_bytes(dir / "log.txt");
  const auto scenes = find_prepared_scenes(dir / "out");
  ASSERT_EQ(scenes.size(), 1u);
  const auto scene = PreparedScene::open(scenes[0]);
  ASSERT_EQ(scene->info().cameras.size(), 6u);
  EXPECT_EQ(scene->info().cameras[0].width, 960);
  const auto depth = scene->depth(0, 0);
  ASSERT_TRUE(depth.defined());
  const auto valid = depth.masked_select(depth > 0);
  EXPECT_GT(valid.numel(), 1000);
  EXPECT_GT(valid.min().item<float>(), 1.0f);
  EXPECT_LT(valid.max().item<float>(), 150.0f);
  // The prepared reader's fast path on a 960-wide JPEG (decoded at full size: 960/2 < 518).
  ResizeOptions ro;
  ro.height = resized_height(960, scene->info().cameras[0].height, ro);
  test::expect_model_view_matches_reference(*scene, 0, 0, ro, "prepared ddad CAMERA_01");
}
}  // namespace trig::data
#endif
