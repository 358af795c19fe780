// Parity with the official VGGT implementation (../shared/golden, made with the official Python
// classes in float64): the vggt_small_golden preset must load the golden weights strictly and
// reproduce every output within 1e-4 × the golden tensor's standard deviation, in float32.

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <sstream>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/io/safetensors.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

namespace trig::model {
namespace {

ModelOptions preset(const std::string& name) {
  const auto cfg = Config::load((test::source_dir() / "configs/model" / (name + ".yaml")).string());
  return read_options<ModelOptions>(cfg, "model");
}

void expect_close(const std::string& name, const at::Tensor& ours, const at::Tensor& golden) {
  ASSERT_TRUE(ours.defined()) << name << " was not produced";
  ASSERT_EQ(ours.sizes(), golden.sizes()) << name;
  const auto g = golden.to(at::kDouble);
  const double tol = 1e-4 * g.std().item<double>();
  const double err = (ours.to(at::kDouble) - g).abs().max().item<double>();
  EXPECT_LE(err, tol) << name << ": max |ours - golden| = " << err << " > " << tol << " (1e-4 x std)";
}

}  // namespace

TEST(ParityVggtSmall, ReproducesEveryGoldenOutput) {
  TRIG_REQUIRE_SHARED(dir, "golden/vggt_small");
  TrigModel model(preset("vggt_small_golden"));
  const auto weights = (dir / "weights.safetensors").string();
  load_state_dict(*model, read_weights(weights), weights);  // strict
  model->eval();
  const auto inputs = io::SafetensorsFile::open(dir / "inputs.safetensors");
  const auto golden = io::SafetensorsFile::open(dir / "outputs.safetensors");
  at::NoGradGuard no_grad;
  const auto images = inputs.tensor("images").to(at::kFloat);
  const auto out = model->forward(images, images.size(1), std::nullopt, /*keep_all_layers=*/true);
  for (size_t i = 0; i < out.aggregator_layers.size(); ++i) {
    expect_close("aggregator_layer" + std::to_string(i), out.aggregator_layers[i],
                 golden.tensor("aggregator_layer" + std::to_string(i)));
  }
  ASSERT_EQ(out.pose_enc_list.size(), 4u);
  for (size_t k = 0; k < out.pose_enc_list.size(); ++k) {
    expect_close("pose_enc_iter" + std::to_string(k), out.pose_enc_list[k], golden.tensor("pose_enc_iter" + std::to_string(k)));
  }
  expect_close("pose_enc", out.pose_enc, golden.tensor("pose_enc"));
  expect_close("depth", out.depth, golden.tensor("depth"));
  expect_close("depth_conf", out.depth_conf, golden.tensor("depth_conf"));
  expect_close("world_points", out.world_points, golden.tensor("world_points"));
  expect_close("world_points_conf", out.world_points_conf, golden.tensor("world_points_conf"));
}

TEST(ParityVggtSmall, ChunkedAttentionKeepsParity) {
  TRIG_REQUIRE_SHARED(dir, "golden/vggt_small");
  auto o = preset("vggt_small_golden");
  o.attention = "chunked";
  o.attention_chunk_mb = 1;  // several chunks per global attention
  TrigModel model(o);
  const auto weights = (dir / "weights.safetensors").string();
  load_state_dict(*model, read_weights(weights), weights);
  model->eval();
  const auto images = io::SafetensorsFile::open(dir / "inputs.safetensors").tensor("images").to(at::kFloat);
  const auto golden = io::SafetensorsFile::open(dir / "outputs.safetensors");
  at::NoGradGuard no_grad;
  const auto out = model->forward(images, images.size(1));
  set_attention_chunk_bytes(int64_t{64} << 20);
  expect_close("depth", out.depth, golden.tensor("depth"));
  expect_close("pose_enc", out.pose_enc, golden.tensor("pose_enc"));
}

TEST(ParityVggtSmall, LoadsTheTorchSaveCheckpointToo) {
  TRIG_REQUIRE_SHARED(pt, "golden/vggt_small/model.pt");
  TrigModel model(preset("vggt_small_golden"));
  load_state_dict(*model, read_weights(pt), pt.string());
  const auto reference = io::SafetensorsFile::open(pt.parent_path() / "weights.safetensors");
  for (const auto& [k, v] : state_dict(*model)) EXPECT_TRUE(at::equal(v, reference.tensor(k))) << k;
}

#ifdef TRIG_TOOLS_DIR
namespace {
int run_tool(const std::string& args) {
  const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/" + args + " --log-level warn";
  return std::system(cmd.c_str());
}
}  // namespace

TEST(ParityVggtSmall, TrigInferTensorsWritesTheGoldenOutputs) {
  TRIG_REQUIRE_SHARED(dir, "golden/vggt_small");
  test::ScratchDir scratch;
  const auto out = scratch / "outputs.safetensors";
  ASSERT_EQ(run_tool("trig_infer --config " + (test::source_dir() / "configs/model/vggt_small_golden.yaml").string() +
                     " --weights " + (dir / "weights.safetensors").string() + " --tensors " +
                     (dir / "inputs.safetensors").string() + " --output " + out.string()),
            0);
  const auto ours = io::SafetensorsFile::open(out);
  const auto golden = io::SafetensorsFile::open(dir / "outputs.safetensors");
  for (const auto& key : golden.keys()) {
    ASSERT_TRUE(ours.has(key)) << key << " missing from trig_infer's output";
    expect_close(key, ours.tensor(key), golden.tensor(key));
  }
}

// VGGT weights converted into a TRIG schedule: with one camera (C = 1), temporal attention spans all
// views, so a `no_rig` TRIG (frame → temporal, temporal_blocks.l ← global_blocks.l) with zero adapters
// must reproduce VGGT exactly — an end-to-end check of trig_convert's key mapping.
TEST(ParityVggtSmall, ConvertedIntoTrigReproducesVggtWithOneCamera) {
  TRIG_REQUIRE_SHARED(dir, "golden/vggt_small");
  test::ScratchDir scratch;
  const auto converted = scratch / "trig.safetensors";
  const std::string config = (test::source_dir() / "configs/model/vggt_small_golden.yaml").string();
  const std::string sets = " --set model.schedule=no_rig --set model.prior.type=decoupled";
  ASSERT_EQ(run_tool("trig_convert --from vggt --input " + (dir / "model.pt").string() + " --config " + config + sets +
                     " --output " + converted.string()),
            0);
  auto o = preset("vggt_small_golden");
  o.schedule = "no_rig";
  o.prior.type = "decoupled";
  TrigModel model(o);
  load_state_dict(*model, read_weights(converted), converted.string());
  model->eval();
  const auto images = io::SafetensorsFile::open(dir / "inputs.safetensors").tensor("images").to(at::kFloat);
  const auto golden = io::SafetensorsFile::open(dir / "outputs.safetensors");
  at::NoGradGuard no_grad;
  const auto out = model->forward(images, /*frames=*/images.size(1), std::nullopt, true);
  for (size_t i = 0; i < out.aggregator_layers.size(); ++i) {
    expect_close("aggregator_layer" + std::to_string(i), out.aggregator_layers[i],
                 golden.tensor("aggregator_layer" + std::to_string(i)));
  }
  expect_close("depth", out.depth, golden.tensor("depth"));
  expect_close("world_points", out.world_points, golden.tensor("world_points"));
  expect_close("pose_enc", out.pose_enc, golden.tensor("pose_enc"));
  // A bad input is one clear error, not a crash.
  EXPECT_NE(run_tool("trig_convert --from vggt --input " + (scratch / "missing.pt").string() + " --config " + config +
                     " --output " + (scratch / "x.safetensors").string() + " 2>/dev/null"),
            0);
}

TEST(ParityVggtSmall, Dinov2CheckpointFillsTheBackbone) {
  TRIG_REQUIRE_SHARED(dir, "golden/vggt_small");
  const auto vggt = io::SafetensorsFile::open(dir / "weights.safetensors");
  NamedTensors dino;
  const std::string prefix = "aggregator.patch_embed.";
  for (const auto& key : vggt.keys()) {
    if (key.rfind(prefix, 0) == 0) dino.emplace_back(key.substr(prefix.size()), vggt.tensor(key));
  }
  auto o = preset("vggt_small_golden");
  o.schedule = "trig";
  o.rig_layers = {0, 3};
  o.prior.type = "decoupled";
  TrigModel model(o);
  const auto report = import_checkpoint(*model, dino, CheckpointKind::kDinov2, "dinov2.pth");
  EXPECT_EQ(report.loaded, static_cast<int64_t>(dino.size()));
  for (const auto& [k, v] : state_dict(*model)) {
    if (k.rfind(prefix, 0) == 0) {
      EXPECT_TRUE(at::equal(v, vggt.tensor(k))) << k;
    }
  }
  dino.emplace_back("head.weight", at::zeros({2}));  // not a backbone key
  EXPECT_THROW(import_checkpoint(*model, dino, CheckpointKind::kDinov2, "dinov2.pth"), Error);
}

TEST(ParityVggt1bKeys, ListKeysEqualsTheOfficialStateDict) {
  TRIG_REQUIRE_SHARED(tsv, "golden/vggt1b_state_dict.tsv");
  test::ScratchDir dir;
  const auto out = dir / "keys.tsv";
  const std::string cmd = std::string(TRIG_TOOLS_DIR) + "/trig_convert --list-keys --log-level warn --config " +
                          (test::source_dir() / "configs/model/vggt_1b.yaml").string() + " > " + out.string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::ifstream golden(tsv), ours(out);
  std::vector<std::string> expected, actual;
  for (std::string line; std::getline(golden, line);) {
    if (line.rfind("track_head.", 0) != 0 && !line.empty()) expected.push_back(line);
  }
  for (std::string line; std::getline(ours, line);) {
    if (!line.empty()) actual.push_back(line);
  }
  ASSERT_EQ(actual.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) EXPECT_EQ(actual[i], expected[i]) << "row " << i;
}
#endif

}  // namespace trig::model
