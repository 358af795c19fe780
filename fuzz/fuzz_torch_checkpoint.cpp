// PyTorch zip checkpoints (.pt / .pth) as model::read_weights reads them: io::TorchCheckpoint::open
// (LibTorch's zip reader, then the safe unpickler with the checkpoint whitelist) and
// io::state_dict_from_pickle, i.e. io::load_state_dict.
//
// An input that starts like a zip ("PK") is the archive; the CRCs of its stored members are
// recomputed first, else every mutated pickle or storage would stop at the CRC check. Any other input
// is the data.pkl of an archive built here around it, with storages data/0 .. data/3 of 64, 256, 8
// and 0 bytes, so that the fuzzer works on the pickle program directly.
// Every tensor must stay inside its storage (checked here, independently of the reader's check).
#include <ATen/ATen.h>

#include <string>

#include "fuzz/fuzz_support.h"
#include "trig/io/torch_checkpoint.h"

namespace {

std::string storage_bytes(size_t n) {
  std::string s(n, '\0');
  for (size_t i = 0; i < n; ++i) s[i] = static_cast<char>(i * 37 + 11);
  return s;
}

std::string archive_around(std::string_view pickle) {
  return trig::fuzz::stored_zip({{"archive/data.pkl", std::string(pickle)},
                                 {"archive/byteorder", "little"},
                                 {"archive/data/0", storage_bytes(64)},
                                 {"archive/data/1", storage_bytes(256)},
                                 {"archive/data/2", storage_bytes(8)},
                                 {"archive/data/3", ""},
                                 {"archive/version", "3\n"}});
}

void check_inside_storage(const std::string& name, const at::Tensor& t) {
  if (t.numel() == 0) return;
  int64_t last = t.storage_offset();
  bool overflow = last < 0;
  for (int64_t d = 0; d < t.dim(); ++d) {
    int64_t step = 0;
    overflow = overflow || t.stride(d) < 0 || __builtin_mul_overflow(t.size(d) - 1, t.stride(d), &step) ||
               __builtin_add_overflow(last, step, &last);
  }
  int64_t end = 0;
  overflow = overflow || __builtin_mul_overflow(last + 1, static_cast<int64_t>(t.element_size()), &end);
  TRIG_FUZZ_ASSERT(!overflow && end <= static_cast<int64_t>(t.storage().nbytes()), name, ": view ", t.sizes(), " stride ",
                   t.strides(), " offset ", t.storage_offset(), " reaches past its ", t.storage().nbytes(), "-byte storage");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const std::string_view input = fuzz::as_view(data, size);
  std::string archive;
  if (input.substr(0, 2) == "PK") {
    archive = std::string(input);
    fuzz::fix_zip_crcs(archive);
  } else {
    archive = archive_around(input);
  }
  const auto path = fuzz::write_input("checkpoint.pt", archive);
  fuzz::run([&] {
    const auto checkpoint = io::TorchCheckpoint::open(path);
    for (const auto& [name, tensor] : io::state_dict_from_pickle(checkpoint.root(), "", checkpoint.path())) {
      check_inside_storage(name, tensor);
    }
  });
  return 0;
}
