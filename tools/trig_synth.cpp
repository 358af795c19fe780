// trig_synth: procedural driving scenes rendered by a CPU ray caster, written in the prepared format
// with exact depth and poses (DESIGN §5.7, §7b).
//
//   trig_synth --output data/synth --scenes 2 --frames 16 --cameras 6 --width 518 --height 294 --seed 0
//   trig_synth --scenes 0 --contact-sheet docs/images/synth_contact_sheet.jpg   (only the sheet)

#include <spdlog/spdlog.h>

#include <chrono>

#include "tools/common/cli.h"
#include "trig/core/error.h"
#include "trig/data/synth.h"
#include "trig/io/image.h"

int main(int argc, char** argv) {
  CLI::App app{"Render procedural driving scenes (images, exact depth, poses) in the prepared scene format", "trig_synth"};
  trig::tools::CommonArgs common;
  trig::tools::add_common_options(app, common);
  trig::data::SynthOptions opt;
  std::string output, sheet_path;
  int64_t sheet_width = 1600;
  bool no_shadows = false, no_jitter = false;
  app.add_option("--output", output, "Folder to write the scenes into (one sub-folder per scene)");
  app.add_option("--scenes", opt.scenes, "Number of scenes")->capture_default_str();
  app.add_option("--first-scene", opt.first_scene, "Index of the first scene (for making a set in shards)")->capture_default_str();
  app.add_option("--frames", opt.frames, "Frames per scene")->capture_default_str();
  app.add_option("--cameras", opt.cameras, "Cameras in the rig (6 = the nuScenes surround rig)")->capture_default_str();
  app.add_option("--width", opt.width, "Image width")->capture_default_str();
  app.add_option("--height", opt.height, "Image height")->capture_default_str();
  app.add_option("--seed", opt.seed, "Random seed (same arguments give byte-identical files)")->capture_default_str();
  app.add_option("--fps", opt.fps, "Frame rate in Hz")->capture_default_str();
  app.add_option("--min-speed", opt.min_speed, "Lowest ego speed, m/s")->capture_default_str();
  app.add_option("--max-speed", opt.max_speed, "Highest ego speed, m/s")->capture_default_str();
  app.add_option("--hfov", opt.hfov_deg, "Horizontal field of view of every camera, degrees")->capture_default_str();
  app.add_option("--max-depth", opt.max_depth, "Depth beyond this camera z (m) is written as 0 (invalid)")->capture_default_str();
  app.add_option("--image-format", opt.image_format, "png (lossless) or jpg")->capture_default_str();
  app.add_flag("--no-shadows", no_shadows, "Skip sun shadows (faster)");
  app.add_flag("--no-rig-jitter", no_jitter, "Mount every scene's cameras exactly at the nominal rig");
  app.add_option("--contact-sheet", sheet_path, "Also write all cameras of frame 0 of the first scene, with depth beneath (.jpg/.png)");
  app.add_option("--contact-sheet-width", sheet_width, "Maximum width of the contact sheet in pixels")->capture_default_str();
  return trig::tools::run_tool(app, common, argc, argv, [&](c10::Device) {
    opt.shadows = !no_shadows;
    opt.rig_jitter = !no_jitter;
    opt.check();
    TRIG_CHECK(opt.scenes == 0 || !output.empty(), "", "--output", "is required when --scenes > 0");
    TRIG_CHECK(opt.scenes > 0 || !sheet_path.empty(), "", "--scenes", "nothing to do: --scenes 0 and no --contact-sheet");
    const auto start = std::chrono::steady_clock::now();
    if (opt.scenes > 0) {
      const auto dirs = trig::data::write_synthetic_scenes(output, opt);
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      spdlog::info("trig_synth: wrote {} scenes to {} in {:.1f} s", dirs.size(), output, seconds);
    }
    if (!sheet_path.empty()) {
      const auto scene = trig::data::generate_scene(opt, opt.first_scene);
      trig::data::RenderOptions render;
      render.max_depth = opt.max_depth;
      render.shadows = opt.shadows;
      const auto views = trig::data::render_frame(scene, 0, render);
      trig::io::write_image(sheet_path, trig::data::contact_sheet(views, opt.max_depth, sheet_width));
      spdlog::info("trig_synth: contact sheet of {} frame 0 written to {}", scene.info.scene, sheet_path);
    }
    return 0;
  });
}
