#include "trig/model/export.h"

#include <torch/csrc/jit/frontend/tracer.h>

#include <algorithm>

#include "trig/geometry/transform.h"

namespace trig::model {
namespace {

// Mirrors an nn::Module tree as TorchScript modules that share the same parameter and buffer
// tensors, so the tracer records them as attributes (GetAttr) rather than constants.
torch::jit::Module mirror(const torch::nn::Module& module, const std::string& path) {
  std::string type = "__torch__.trig." + (path.empty() ? std::string("TrigModel") : path);
  std::replace(type.begin(), type.end(), '-', '_');
  torch::jit::Module out{c10::QualifiedName(type)};
  for (const auto& p : module.named_parameters(/*recurse=*/false)) out.register_parameter(p.key(), p.value(), false);
  for (const auto& b : module.named_buffers(/*recurse=*/false)) out.register_buffer(b.key(), b.value());
  for (const auto& child : module.named_children()) {
    out.register_module(child.key(), mirror(*child.value(), (path.empty() ? "" : path + "_") + "m" + child.key()));
  }
  return out;
}

std::vector<at::Tensor> flatten_outputs(const ModelOutputs& o) {
  return {o.pose_enc, o.depth, o.depth_conf, o.world_points, o.world_points_conf, o.scale};
}

}  // namespace

std::vector<at::Tensor> example_inputs(const ExportSpec& spec) {
  const int64_t s = spec.frames * spec.cameras;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(0);
  std::vector<at::Tensor> inputs = {at::rand({1, s, 3, spec.height, spec.width}, gen)};
  if (spec.with_prior) {
    std::vector<at::Tensor> poses;
    for (int64_t t = 0; t < spec.frames; ++t) {
      for (int64_t c = 0; c < spec.cameras; ++c) {
        const auto r = geometry::rotation_from_axis_angle(at::tensor({0.0, 1.0, 0.0}, at::kDouble),
                                                          at::scalar_tensor(6.283185307179586 * c / spec.cameras, at::kDouble));
        const auto ref_from_cam = geometry::make_transform(r, at::tensor({0.1 * c, 0.0, 5.0 * t}, at::kDouble));
        poses.push_back(geometry::invert_rigid(ref_from_cam));
      }
    }
    inputs.push_back(at::stack(poses).unsqueeze(0).to(at::kFloat));
    auto k = at::zeros({1, s, 3, 3});
    k.select(-2, 0).select(-1, 0).fill_(0.8 * spec.width);
    k.select(-2, 1).select(-1, 1).fill_(0.8 * spec.width);
    k.select(-2, 0).select(-1, 2).fill_(spec.width / 2.0);
    k.select(-2, 1).select(-1, 2).fill_(spec.height / 2.0);
    k.select(-2, 2).select(-1, 2).fill_(1.0);
    inputs.push_back(k);
  }
  return inputs;
}

torch::jit::Module export_torchscript(TrigModelImpl& model, const ExportSpec& spec) {
  model.eval();
  at::NoGradGuard no_grad;
  auto module = mirror(model, "");
  const auto inputs = example_inputs(spec);
  torch::jit::Stack stack(inputs.begin(), inputs.end());
  auto traced = [&](torch::jit::Stack in) -> torch::jit::Stack {
    std::optional<PriorInputs> prior;
    if (spec.with_prior) prior = PriorInputs{in.at(1).toTensor(), in.at(2).toTensor()};
    const auto out = model.forward(in.at(0).toTensor(), spec.frames, prior);
    const auto tensors = flatten_outputs(out);
    return {c10::ivalue::Tuple::create(std::vector<c10::IValue>(tensors.begin(), tensors.end()))};
  };
  auto state = torch::jit::tracer::trace(std::move(stack), traced, [](const at::Tensor&) { return std::string(); },
                                         /*strict=*/false, /*force_outplace=*/false, &module)
                   .first;
  auto* fn = module._ivalue()->compilation_unit()->create_function(
      c10::QualifiedName(*module.type()->name(), "forward"), state->graph);
  module.type()->addMethod(fn);
  return module;
}

double max_relative_difference(TrigModelImpl& model, torch::jit::Module& traced, const ExportSpec& spec,
                               const std::vector<at::Tensor>& inputs) {
  model.eval();
  at::NoGradGuard no_grad;
  std::optional<PriorInputs> prior;
  if (spec.with_prior) prior = PriorInputs{inputs.at(1), inputs.at(2)};
  const auto native = flatten_outputs(model.forward(inputs.at(0), spec.frames, prior));
  const auto result = traced.forward(std::vector<c10::IValue>(inputs.begin(), inputs.end())).toTuple()->elements();
  TORCH_CHECK(result.size() == native.size(), "exported module returned ", result.size(), " outputs, expected ",
              native.size());
  double worst = 0;
  for (size_t i = 0; i < native.size(); ++i) {
    const auto b = native[i].to(at::kDouble), a = result[i].toTensor().to(at::kDouble);
    TORCH_CHECK(a.sizes() == b.sizes(), "output ", i, ": exported shape ", a.sizes(), " != native ", b.sizes());
    const double scale = std::max(b.abs().max().item<double>(), 1e-12);
    worst = std::max(worst, (a - b).abs().max().item<double>() / scale);
  }
  return worst;
}

}  // namespace trig::model
