#pragma once
// PyTorch zip checkpoints as written by Python's torch.save (`.pt` / `.pth`, format >= 1.6) and
// by LibTorch's torch::pickle_save: a zip archive
//   <archive>/data.pkl     pickle program of the saved object (protocol 2)
//   <archive>/data/<key>   raw little-endian bytes of each storage
//   <archive>/version      format version;  <archive>/byteorder  "little" (optional)
// where the prefix folder <archive> varies ("archive", the file stem, ...).
// The zip container is read by LibTorch's own caffe2::serialize::PyTorchStreamReader, the pickle by
// the safe unpickler (pickle.h) with a whitelist of the globals torch.save emits:
//   collections.OrderedDict, torch._utils._rebuild_tensor_v2 / _v3 / _rebuild_parameter /
//   _rebuild_parameter_with_state, torch.{Double,Float,Half,BFloat16,Long,Int,Short,Char,Byte,Bool}
//   Storage, torch.UntypedStorage, the torch.<dtype> objects, torch.jit._pickle.restore_type_tag.
// Persistent ids are ('storage', storage_type, key, location, numel); every location loads to CPU.
// Tensors sharing a storage key share one at::Storage (views alias as in Python); offsets, sizes
// and strides are kept and checked against the storage size. requires_grad is not restored: weights
// load as plain tensors. Legacy (pre-1.6, non-zip) checkpoints and TorchScript archives are
// rejected with a trig::Error naming the file, as is every other problem.

#include <filesystem>
#include <string>
#include <vector>

#include "trig/io/pickle.h"
#include "trig/io/safetensors.h"  // NamedTensors

namespace trig::io {

class TorchCheckpoint {
 public:
  // Reads the whole archive (every storage the pickle references is loaded into memory).
  static TorchCheckpoint open(const std::filesystem::path& path);

  const std::string& path() const { return path_; }
  // The unpickled object (for a state dict: a Dict of Tensor values).
  const PickleValue& root() const { return root_; }
  // Record names in the archive, without the prefix folder.
  const std::vector<std::string>& records() const { return records_; }

 private:
  std::string path_;
  PickleValue root_;
  std::vector<std::string> records_;
};

// The state dict of a checkpoint as (name, tensor) in the file's order, nested dicts flattened with
// '.'. With `key` empty: the root's "model", "state_dict" or "module" entry when it has one that is
// a dict (checked in that order), else the root itself. With `key` given: root[key] (an error lists
// the root's keys when it is absent). The chosen value must be a dict of string keys whose leaves
// are tensors; any other leaf, an empty state dict or a name clash is an error naming the key.
NamedTensors load_state_dict(const std::filesystem::path& path, const std::string& key = "");

// Same, for an already unpickled value (`file` labels errors).
NamedTensors state_dict_from_pickle(const PickleValue& root, const std::string& key, const std::string& file);

}  // namespace trig::io
