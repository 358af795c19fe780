// safetensors files: io::SafetensorsFile::open and its tensors, as model::read_weights, trig_info and
// the checkpoint reader load them, and infer::read_prediction (trig_eval's prediction files) on the
// same bytes. Each tensor's offsets are checked against the data region computed here from the
// length field, and its bytes are read: the tensors view the memory map, where AddressSanitizer
// cannot see an overread.
#include <ATen/ATen.h>

#include <cstring>

#include "fuzz/fuzz_support.h"
#include "trig/eval/protocol.h"
#include "trig/io/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace trig;
  const auto path = fuzz::write_input("input.safetensors", fuzz::as_view(data, size));
  fuzz::run([&] {
    const auto file = io::SafetensorsFile::open(path);
    uint64_t header = 0;
    std::memcpy(&header, data, sizeof header);  // open() succeeded: the file has its 8-byte length
    const uint64_t region = size - 8 - header;
    for (const auto& name : file.keys()) {
      const auto& info = file.info(name);
      TRIG_FUZZ_ASSERT(info.begin <= info.end && info.end <= region, name, ": bytes [", info.begin, ", ", info.end,
                       ") are not inside the ", region, "-byte data region");
      const at::Tensor t = file.tensor(name);
      TRIG_FUZZ_ASSERT(t.scalar_type() == info.dtype && t.sizes().vec() == info.shape && t.is_contiguous(), name,
                       ": tensor ", t.sizes(), " ", t.scalar_type(), " does not match its header entry");
      const uint64_t bytes = static_cast<uint64_t>(t.numel()) * t.element_size();
      TRIG_FUZZ_ASSERT(bytes == info.bytes(), name, ": ", bytes, " tensor bytes for a ", info.bytes(), "-byte entry");
      if (bytes > 0) {
        const auto* p = static_cast<const uint8_t*>(t.data_ptr());
        uint8_t sum = 0;
        for (uint64_t i = 0; i < bytes; ++i) sum = static_cast<uint8_t>(sum + p[i]);
        volatile uint8_t sink = sum;
        (void)sink;
      }
    }
    const auto all = file.load_all();
    TRIG_FUZZ_ASSERT(all.size() == file.keys().size(), all.size(), " tensors loaded, ", file.keys().size(), " keys");
    (void)file.metadata();
  });
  fuzz::run([&] { infer::read_prediction(path); });
  return 0;
}
