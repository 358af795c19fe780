# One precompiled header for the whole build: LibTorch's ATen and nn::Module headers, which most
# translation units include and which cost ~11 of the ~35 s a model file takes to compile here
# (docs/benchmarks.md, "Build time"). trig_core builds it; every other target reuses that one file
# (REUSE_FROM), so it is compiled once per build folder. GCC and clang: GCC ignores a PCH whose flags do
# not match a file's (it warns with -Winvalid-pch and parses the headers as usual) and clang rejects
# it, so every target that reuses it compiles with the same flags (executables as -fPIC, below); the
# fuzz build (clang, every file under the same sanitizer flags) uses it too. Other compilers build
# without one.
option(TRIG_PCH "Precompile LibTorch's headers once (GCC, clang)" ON)
set(TRIG_PCH_ACTIVE OFF)
if(TRIG_PCH AND CMAKE_CXX_COMPILER_ID MATCHES "^(GNU|Clang)$")
  set(TRIG_PCH_ACTIVE ON)
  message(STATUS "trig: precompiled LibTorch headers (TRIG_PCH)")
endif()

# trig_use_pch(target): trig_core precompiles, the others reuse its header.
function(trig_use_pch target)
  if(NOT TRIG_PCH_ACTIVE)
    return()
  endif()
  if(target STREQUAL "trig_core")
    target_precompile_headers(trig_core PRIVATE <ATen/ATen.h> <torch/nn/module.h>)
    return()
  endif()
  get_target_property(type ${target} TYPE)
  if(type STREQUAL "EXECUTABLE")
    # The header is compiled as position-independent library code (-fPIC) and GCC accepts it only in
    # files compiled the same way: executables take -fPIC instead of -fPIE (still linked as PIE).
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE OFF)
    target_compile_options(${target} PRIVATE -fPIC)
  endif()
  target_precompile_headers(${target} REUSE_FROM trig_core)
endfunction()
