// RecordFunction::inputs() in a TU of its own, compiled with NDEBUG whatever the build type
// (trig/CMakeLists.txt). LibTorch's libraries are built with NDEBUG; without it, the inline accessor
// asserts a debug-only member (`inputs_valid_`) that the release library never sets and reads it from
// past the library's layout. Only this one accessor needs the library's view, so only this file gets
// it: the rest of a Debug build keeps its assertions.
#include <ATen/record_function.h>

namespace trig::detail {

c10::ArrayRef<const c10::IValue> record_function_inputs(const at::RecordFunction& fn) { return fn.inputs(); }

}  // namespace trig::detail
