// trig_prepare: convert a dataset's native files into the prepared scene format (DESIGN §5.6),
// images resized to 960 px wide (Waymo 576, the paper's appendix) with K following the resize and
// LiDAR depth resized by keeping the nearest valid value per pixel.
//
//   trig_prepare --dataset nuscenes --root /data/nuscenes --output /data/prepared/nuscenes --split val

#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <chrono>
#include <filesystem>

#include "tools/common/cli.h"
#include "trig/core/error.h"
#include "trig/core/log.h"
#include "trig/data/prepared.h"
#include "trig/data/transforms.h"

int main(int argc, char** argv) {
  CLI::App app{"Convert nuScenes / KITTI / Waymo / DDAD / OpenScene into TRIG's prepared scene format", "trig_prepare"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  std::string dataset, root, output, split, format = "jpg";
  int64_t max_scenes = 0, width = 0;
  std::vector<std::string> extra;
  app.add_option("--dataset", dataset, "nuscenes, kitti, waymo, ddad, openscene (or prepared)")->required();
  app.add_option("--root", root, "The dataset's root folder")->required();
  app.add_option("--output", output, "Output folder (one sub-folder per scene)")->required();
  app.add_option("--split", split, "Split name or a file listing scene names");
  app.add_option("--max-scenes", max_scenes, "Convert at most N scenes (0 = all)");
  app.add_option("--width", width, "Output image width (0 = 960; Waymo 576); the height keeps the aspect ratio");
  app.add_option("--format", format, "Image format: jpg or png")->check(CLI::IsMember({"jpg", "png"}));
  app.add_option("--reader-option", extra, "Reader-specific setting key=value (repeatable)");
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device) {
    trig::data::ReaderOptions options;
    options.type = dataset;
    options.root = root;
    options.split = split;
    options.max_scenes = max_scenes;
    for (const auto& kv : extra) {
      const auto eq = kv.find('=');
      if (eq == std::string::npos || eq == 0) throw trig::Error("", "--reader-option", "expected key=value, got '" + kv + "'");
      options.extra[kv.substr(0, eq)] = kv.substr(eq + 1);
    }
    const int64_t out_width = width > 0 ? width : (dataset == "waymo" ? 576 : 960);
    const auto scenes = trig::data::open_scenes(options);
    spdlog::info("{}: {} scene(s) from {}", dataset, scenes.size(), root);
    int64_t views = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (size_t s = 0; s < scenes.size(); ++s) {
      const auto& info = scenes[s]->info();
      trig::data::SceneInfo header = info;
      // Each camera to out_width, its height rounded to whole pixels (patch size 1: no crop or pad).
      std::vector<trig::data::ResizeOptions> resize(header.cameras.size());
      for (size_t c = 0; c < header.cameras.size(); ++c) {
        auto& cam = header.cameras[c];
        resize[c].width = out_width;
        resize[c].patch_size = 1;
        resize[c].height = trig::data::resized_height(cam.width, cam.height, resize[c]);
        cam.K = trig::data::scale_intrinsics(cam.K, cam.width, cam.height, out_width, resize[c].height);
        cam.width = out_width;
        cam.height = resize[c].height;
      }
      trig::data::PreparedSceneWriter writer(std::filesystem::path(output) / info.scene, header, {format});
      const int64_t n_cams = static_cast<int64_t>(info.cameras.size());
      for (size_t f = 0; f < info.frames.size(); ++f) {
        std::vector<at::Tensor> images(n_cams), depth(n_cams);
        bool any_depth = false;
        std::vector<std::exception_ptr> errors(n_cams);
        at::parallel_for(0, n_cams, 1, [&](int64_t begin, int64_t end) {
          for (int64_t c = begin; c < end; ++c) {
            try {
              // The readers' fast path: resized while decoding, LiDAR binned onto the output grid.
              auto view = scenes[s]->model_view(f, static_cast<size_t>(c), resize[c]);
              images[c] = std::move(view.image);
              depth[c] = std::move(view.depth);
            } catch (...) {
              errors[c] = std::current_exception();
            }
          }
        });
        for (const auto& e : errors) {
          if (e) std::rethrow_exception(e);
        }
        for (const auto& d : depth) any_depth = any_depth || d.defined();
        writer.add_frame(info.frames[f].timestamp_us, info.frames[f].world_from_ego, images,
                         any_depth ? depth : std::vector<at::Tensor>{}, info.frames[f].world_from_cam);
        views += n_cams;
      }
      writer.finish();
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      spdlog::info("[{}/{}] {}: {} frames x {} cameras ({:.1f} views/s)", s + 1, scenes.size(), info.scene,
                   info.frames.size(), n_cams, views / std::max(secs, 1e-9));
    }
    spdlog::info("wrote {} views to {}", views, output);
    return 0;
  });
}
