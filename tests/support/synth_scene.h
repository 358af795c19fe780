#pragma once
// One small synthetic scene's options (trig/data/synth.h) for the tests that stream or score drives.
// Header-only: it needs trig_data, which those test binaries link.

#include "trig/data/synth.h"

namespace trig::test {

inline data::SynthOptions one_scene(int64_t frames, int64_t cameras = 2, int64_t seed = 0, int64_t width = 112,
                                    int64_t height = 56) {
  data::SynthOptions so;
  so.scenes = 1;
  so.frames = frames;
  so.cameras = cameras;
  so.width = width;
  so.height = height;
  so.seed = seed;
  return so;
}

}  // namespace trig::test
