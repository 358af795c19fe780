// trig_infer --tensors: run a model on the `images` tensor of a safetensors file and write every output
// under the names of the golden VGGT outputs.
//
//   trig_infer --config configs/model/vggt_small_golden.yaml --weights weights.safetensors
//              --tensors inputs.safetensors --output outputs.safetensors
//
// Input tensors: images (B,S,3,H,W) in [0,1]; optional prior cam_from_ref (B,S,4,4, metres, view 0 =
// identity) with intrinsics (B,S,3,3). Outputs: pose_enc_iter{k}, pose_enc, depth, depth_conf,
// world_points, world_points_conf, aggregator_layer{i}, and with a prior metric_depth,
// metric_world_points, metric_pose_enc and scale.

#include <ATen/ATen.h>

#include <chrono>

#include "tools/common/cli.h"
#include "trig/core/log.h"
#include "trig/core/config.h"
#include "trig/io/safetensors.h"
#include "trig/model/trig_model.h"
#include "trig/model/weights.h"

int main(int argc, char** argv) {
  CLI::App app{"Run a TRIG model on tensors from a safetensors file", "trig_infer"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string config_path, weights, tensors, output;
  std::vector<std::string> overrides;
  int64_t frames = 0;
  bool all_layers = true;
  app.add_option("--config", config_path, "Model config (YAML with a model: section)")->required();
  app.add_option("--set", overrides, "Override a config key (repeatable)");
  app.add_option("--weights", weights, "Model weights (.safetensors, .pt or .pth)")->required();
  app.add_option("--tensors", tensors, "Input safetensors with `images` (B,S,3,H,W)")->required();
  app.add_option("--output", output, "Output safetensors")->required();
  app.add_option("--frames", frames, "T, the number of timestamps (S = T·C, time-major); default S (one camera)");
  app.add_option("--all-layers", all_layers, "Also write every aggregator layer (aggregator_layer{i})");
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device device) {
    const auto config = trig::Config::load(config_path, overrides);
    const auto options = trig::read_options<trig::model::ModelOptions>(config, "model");
    trig::model::TrigModel model(options);
    trig::model::load_state_dict(*model, trig::model::read_weights(weights), weights);
    model->eval();
    model->to(device);
    const auto in = trig::io::SafetensorsFile::open(tensors);
    const auto images = in.tensor("images").to(device, at::kFloat);
    TRIG_CHECK(images.dim() == 5, tensors, "images", "expected (B,S,3,H,W), got ", images.sizes());
    const int64_t s = images.size(1);
    const int64_t t = frames > 0 ? frames : s;
    std::optional<trig::model::PriorInputs> prior;
    if (in.has("cam_from_ref")) {
      TRIG_CHECK(in.has("intrinsics"), tensors, "intrinsics", "a prior needs intrinsics next to cam_from_ref");
      prior = trig::model::PriorInputs{in.tensor("cam_from_ref").to(device, at::kFloat), in.tensor("intrinsics").to(device, at::kFloat)};
    }
    at::NoGradGuard no_grad;
    const auto t0 = std::chrono::steady_clock::now();
    const auto out = model->forward(images, t, prior, all_layers);
    spdlog::info("forward of {} views at {}x{}: {:.2f} s", s, images.size(3), images.size(4),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    trig::io::NamedTensors result;
    for (size_t k = 0; k < out.pose_enc_list.size(); ++k) result.emplace_back("pose_enc_iter" + std::to_string(k), out.pose_enc_list[k]);
    if (out.pose_enc.defined()) result.emplace_back("pose_enc", out.pose_enc);
    if (out.depth.defined()) {
      result.emplace_back("depth", out.depth);
      result.emplace_back("depth_conf", out.depth_conf);
    }
    if (out.world_points.defined()) {
      result.emplace_back("world_points", out.world_points);
      result.emplace_back("world_points_conf", out.world_points_conf);
    }
    for (size_t i = 0; i < out.aggregator_layers.size(); ++i) {
      if (out.aggregator_layers[i].defined()) result.emplace_back("aggregator_layer" + std::to_string(i), out.aggregator_layers[i]);
    }
    if (out.metric) {
      result.emplace_back("scale", out.scale);
      if (out.depth.defined()) result.emplace_back("metric_depth", out.metric_depth());
      if (out.world_points.defined()) result.emplace_back("metric_world_points", out.metric_world_points());
      if (out.pose_enc.defined()) result.emplace_back("metric_pose_enc", out.metric_pose_enc());
    } else {
      spdlog::info("no camera prior given: outputs are in the clip's normalised units, not metres");
    }
    trig::io::save_safetensors(output, result, {{"model", options.name}});
    spdlog::info("wrote {} tensors to {}", result.size(), output);
    return 0;
  });
}
