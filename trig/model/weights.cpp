#include "trig/model/weights.h"

#include <ATen/ATen.h>

#include <set>
#include <sstream>
#include <unordered_map>

#include "trig/core/config.h"
#include "trig/core/error.h"
#include "trig/io/torch_checkpoint.h"

namespace trig::model {
namespace {

std::string shape_str(at::IntArrayRef s) {
  std::ostringstream os;
  os << s;
  return os.str();
}

bool starts_with(const std::string& s, const std::string& prefix) { return s.rfind(prefix, 0) == 0; }

// Replaces "<prefix>.<group>.<l>." by "<prefix>.<other>.<l>." (block-group remapping).
bool remap_group(const std::string& key, const std::string& from, const std::string& to, std::string& out) {
  const std::string pat = "aggregator." + from + ".";
  if (!starts_with(key, pat)) return false;
  out = "aggregator." + to + "." + key.substr(pat.size());
  return true;
}

bool is_prior_key(const std::string& key) {
  return starts_with(key, "aggregator.traj_encoder.") || starts_with(key, "aggregator.rig_encoder.") ||
         starts_with(key, "aggregator.camera_adapters.") || starts_with(key, "aggregator.pose_embeddings.");
}

void report_and_throw(const std::string& source, const std::vector<std::string>& missing,
                      const std::vector<std::string>& unexpected, const std::vector<std::string>& mismatched) {
  if (missing.empty() && unexpected.empty() && mismatched.empty()) return;
  std::ostringstream os;
  os << "weights do not match the model:";
  auto list = [&](const char* what, const std::vector<std::string>& keys) {
    if (keys.empty()) return;
    os << " " << keys.size() << " " << what << " [";
    for (size_t i = 0; i < keys.size(); ++i) os << (i ? ", " : "") << keys[i];
    os << "];";
  };
  list("missing", missing);
  list("unexpected", unexpected);
  list("mis-shaped", mismatched);
  std::string msg = os.str();
  msg.pop_back();
  throw Error(source, "", msg);
}

}  // namespace

NamedTensors state_dict(const torch::nn::Module& module) {
  NamedTensors out;
  for (const auto& p : module.named_parameters(/*recurse=*/true)) out.emplace_back(p.key(), p.value());
  for (const auto& b : module.named_buffers(/*recurse=*/true)) out.emplace_back(b.key(), b.value());
  return out;
}

void load_state_dict(torch::nn::Module& module, const NamedTensors& tensors, const std::string& source) {
  std::unordered_map<std::string, at::Tensor> given;
  for (const auto& [k, v] : tensors) given[k] = v;
  std::vector<std::string> missing, unexpected, mismatched;
  const auto target = state_dict(module);
  std::set<std::string> known;
  for (const auto& [k, v] : target) {
    known.insert(k);
    const auto it = given.find(k);
    if (it == given.end()) {
      missing.push_back(k);
    } else if (it->second.sizes() != v.sizes()) {
      mismatched.push_back(k + " (model " + shape_str(v.sizes()) + ", file " + shape_str(it->second.sizes()) + ")");
    }
  }
  for (const auto& [k, v] : tensors) {
    if (!known.count(k)) unexpected.push_back(k);
  }
  report_and_throw(source, missing, unexpected, mismatched);
  at::NoGradGuard no_grad;
  for (auto& [k, v] : target) v.copy_(given.at(k));
}

NamedTensors read_weights(const std::filesystem::path& path) {
  TRIG_CHECK(std::filesystem::exists(path), path.string(), "", "weights file or checkpoint folder not found");
  // A training checkpoint folder (trig/train/checkpoint.h) holds the weights as model.safetensors.
  if (std::filesystem::is_directory(path)) {
    const auto model = path / "model.safetensors";
    TRIG_CHECK(std::filesystem::is_regular_file(model), path.string(), "",
               "is a folder but not a training checkpoint (no model.safetensors in it)");
    return io::SafetensorsFile::open(model).load_all();
  }
  const auto ext = path.extension().string();
  if (ext == ".safetensors") return io::SafetensorsFile::open(path).load_all();
  if (ext == ".pt" || ext == ".pth" || ext == ".bin") return io::load_state_dict(path);
  TRIG_FAIL(path.string(), "", "unknown weights format '", ext, "' (use .safetensors, .pt or .pth)");
}

void save_weights(const std::filesystem::path& path, const torch::nn::Module& module,
                  const std::map<std::string, std::string>& metadata) {
  io::save_safetensors(path, state_dict(module), metadata);
}

CheckpointKind parse_checkpoint_kind(const std::string& name) {
  check_choice(name, {"vggt", "dinov2", "omnivggt"}, "--from");
  if (name == "dinov2") return CheckpointKind::kDinov2;
  if (name == "omnivggt") return CheckpointKind::kOmniVggt;
  return CheckpointKind::kVggt;
}

ImportReport import_checkpoint(torch::nn::Module& model, const NamedTensors& source, CheckpointKind kind,
                               const std::string& source_name) {
  std::unordered_map<std::string, at::Tensor> src;
  for (const auto& [k, v] : source) src[k] = v;
  std::set<std::string> used;
  ImportReport report;
  std::vector<std::string> mismatched, missing;
  NamedTensors resolved;
  for (const auto& [key, value] : state_dict(model)) {
    std::string from = key;
    if (kind == CheckpointKind::kDinov2) {
      const std::string prefix = "aggregator.patch_embed.";
      if (!starts_with(key, prefix)) {
        report.initialised.push_back(key);
        continue;
      }
      from = key.substr(prefix.size());
    } else {
      std::string mapped;
      if (remap_group(key, "temporal_blocks", "global_blocks", mapped) ||
          remap_group(key, "rig_frame_blocks", "frame_blocks", mapped)) {
        from = mapped;
      }
      const bool prior_from_source = kind == CheckpointKind::kOmniVggt &&
                                     (starts_with(key, "aggregator.pose_embeddings.") ||
                                      starts_with(key, "aggregator.camera_adapters."));
      if (is_prior_key(key) && !prior_from_source) {
        report.initialised.push_back(key);
        continue;
      }
    }
    const auto it = src.find(from);
    if (it == src.end()) {
      // A TRIG block with no counterpart is a real mismatch (e.g. a deeper config than the checkpoint).
      missing.push_back(key + " (expected '" + from + "' in the checkpoint)");
      continue;
    }
    used.insert(from);
    if (it->second.sizes() != value.sizes()) {
      mismatched.push_back(key + " <- " + from + " (model " + shape_str(value.sizes()) + ", checkpoint " +
                           shape_str(it->second.sizes()) + ")");
      continue;
    }
    resolved.emplace_back(key, it->second);
  }
  std::vector<std::string> stray;
  for (const auto& [k, v] : source) {
    if (used.count(k)) continue;
    const bool known_unused =
        ((kind == CheckpointKind::kVggt || kind == CheckpointKind::kOmniVggt) && starts_with(k, "track_head.")) ||
        (kind == CheckpointKind::kOmniVggt &&
         (starts_with(k, "aggregator.depth_patch_embed.") || k == "aggregator.depth_placeholder"));
    if (known_unused) {
      report.ignored.push_back(k);
    } else {
      stray.push_back(k);
    }
  }
  // A source key counts as used once any target read it (a VGGT frame block feeds both frame_blocks.l
  // and rig_frame_blocks.l).
  report_and_throw(source_name, missing, stray, mismatched);
  at::NoGradGuard no_grad;
  std::unordered_map<std::string, at::Tensor> target;
  for (const auto& [k, v] : state_dict(model)) target[k] = v;
  for (const auto& [k, v] : resolved) target.at(k).copy_(v);
  report.loaded = static_cast<int64_t>(resolved.size());
  return report;
}

}  // namespace trig::model
