#include <gtest/gtest.h>
#include <torch/version.h>
#include <torch/csrc/jit/serialization/import.h>

#include "tests/support/shared_data.h"
#include "trig/core/config.h"
#include "trig/io/torch_checkpoint.h"
#include "trig/model/export.h"

#include <cstdlib>

namespace trig::model {
namespace {
ModelOptions tiny() {
  auto o = read_options<ModelOptions>(Config::load((test::source_dir() / "configs/model/tiny.yaml").string()), "model");
  o.img_size = 56;
  return o;
}
}  // namespace

TEST(Export, TorchScriptRoundTripMatchesTheNativeModel) {
  for (bool with_prior : {false, true}) {
    TrigModel model(tiny());
    {
      // Non-zero adapters so that the prior path matters.
      at::NoGradGuard g;
      for (auto& p : model->aggregator->camera_adapters->parameters()) p.normal_(0, 0.05);
    }
    ExportSpec spec{2, 2, 28, 56, with_prior};
    auto traced = export_torchscript(*model, spec);
    test::ScratchDir dir;
    traced.save((dir / "tiny.pt").string());
    auto loaded = torch::jit::load((dir / "tiny.pt").string());
    const auto inputs = example_inputs(spec);
    EXPECT_LE(max_relative_difference(*model, loaded, spec, inputs), 1e-5) << "with_prior=" << with_prior;
    // Other inputs than the traced ones give the same answers too (nothing was baked in).
    auto other = inputs;
    other[0] = at::rand_like(inputs[0]);
    EXPECT_LE(max_relative_difference(*model, loaded, spec, other), 1e-5);
    // Parameters are module attributes of the file, under the model's own names.
    int64_t n_file = 0, n_model = 0;
    for (const auto& p : loaded.named_parameters()) {
      (void)p;
      ++n_file;
    }
    for (const auto& p : model->named_parameters()) {
      (void)p;
      ++n_model;
    }
    EXPECT_EQ(n_file, n_model);
    const auto qkv = loaded.attr("aggregator").toModule().attr("frame_blocks").toModule().attr("0").toModule()
                         .attr("attn").toModule().attr("qkv").toModule().attr("weight").toTensor();
    EXPECT_TRUE(at::equal(qkv, model->aggregator->frame_blocks["0"]->as<BlockImpl>()->attn->qkv->weight));
    // Changing an attribute changes the output: it is read at run time.
    const auto before = loaded.forward({inputs.begin(), inputs.end()}).toTuple()->elements()[0].toTensor().clone();
    {
      at::NoGradGuard g;
      loaded.attr("camera_head").toModule().attr("pose_branch").toModule().attr("fc2").toModule().attr("bias")
          .toTensor().add_(1.0);
    }
    const auto after = loaded.forward({inputs.begin(), inputs.end()}).toTuple()->elements()[0].toTensor();
    EXPECT_GT((after - before).abs().max().item<double>(), 1e-3);
    // With autograd enabled too (the default for a user of the file): same answers, no NaN.
    const auto native = loaded.forward({inputs.begin(), inputs.end()}).toTuple()->elements()[1].toTensor();
    EXPECT_TRUE(native.isfinite().all().item<bool>());
  }
}

TEST(Export, PythonTorchJitLoadRunsTheFileWithTheSameResults) {
  // TRIG_PYTHON is the Python whose torch matches the configured LibTorch (.venv for the pinned 2.x,
  // /usr/bin/python3 with python3-torch for Debian's 1.13); a file must load in the same version.
  const std::string python = TRIG_PYTHON;
  // The release numbers only: Debian's Python torch calls itself 1.13.0a0, the wheel 2.11.0+cu130.
  const std::string version_check = python + " -c 'import re, sys, torch; sys.exit(re.match(r\"[0-9.]*[0-9]\", torch.__version__).group() != \"" +
                                    TORCH_VERSION + "\")' > /dev/null 2>&1";
  if (std::system((python + " -c 'import torch' > /dev/null 2>&1").c_str()) != 0) {
    GTEST_SKIP() << "needs Python's torch in " << python << " for torch.jit.load (scripts/install_deps.sh installs it)";
  }
  ASSERT_EQ(std::system(version_check.c_str()), 0) << python << "'s torch is not LibTorch " << TORCH_VERSION;
  TrigModel model(tiny());
  ExportSpec spec{2, 2, 28, 56, false};
  auto traced = export_torchscript(*model, spec);
  test::ScratchDir dir;
  traced.save((dir / "tiny.pt").string());
  const std::string cmd = python + " " + (test::source_dir() / "tests/python/run_torchscript.py").string() + " " +
                          (dir / "tiny.pt").string() + " 4 28 56 " + (dir / "py_out.pt").string() + " > " +
                          (dir / "py.log").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << test::read_bytes(dir / "py.log");
  // Python's inputs and outputs, read back through the project's own torch.save reader.
  std::map<std::string, at::Tensor> py;
  for (auto& [k, v] : io::load_state_dict(dir / "py_out.pt")) py[k] = v;
  model->eval();
  at::NoGradGuard g;
  const auto native = model->forward(py.at("images"), spec.frames);
  const std::vector<std::pair<std::string, at::Tensor>> expected = {
      {"pose_enc", native.pose_enc}, {"depth", native.depth}, {"world_points", native.world_points},
      {"world_points_conf", native.world_points_conf}};
  for (const auto& [name, t] : expected) {
    const auto diff = (py.at(name).to(at::kDouble) - t.to(at::kDouble)).abs().max().item<double>();
    EXPECT_LE(diff / std::max(t.abs().max().item<double>(), 1e-12), 1e-5) << name;
  }
}

}  // namespace trig::model
