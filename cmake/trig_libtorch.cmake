# Finds the LibTorch named by TRIG_LIBTORCH and sets TRIG_PYTHON, the Python whose `torch` matches it
# (the export test loads TorchScript files with it).
if(TRIG_LIBTORCH STREQUAL "venv")
  file(GLOB _trig_torch_cmake "${TRIG_VENV}/lib/python3*/site-packages/torch/share/cmake/Torch/TorchConfig.cmake")
  if(NOT _trig_torch_cmake)
    message(FATAL_ERROR
      "trig: no torch in ${TRIG_VENV}. Run `bash scripts/install_deps.sh` (it installs torch ${TRIG_TORCH_PIN} "
      "there), pass -DTRIG_VENV=<venv with torch>, or build against Debian's LibTorch 1.13 with -DTRIG_LIBTORCH=system.")
  endif()
  list(GET _trig_torch_cmake 0 _trig_torch_cmake)
  get_filename_component(Torch_DIR "${_trig_torch_cmake}" DIRECTORY)
  set(Torch_DIR "${Torch_DIR}" CACHE PATH "LibTorch's CMake folder" FORCE)
  set(TRIG_PYTHON "${TRIG_VENV}/bin/python" CACHE FILEPATH "Python whose torch matches the LibTorch" FORCE)
  # A CUDA wheel: its CMake files look for the CUDA toolkit; nvcc is not on every PATH.
  if(NOT CMAKE_CUDA_COMPILER AND NOT DEFINED ENV{CUDACXX} AND EXISTS /usr/local/cuda/bin/nvcc)
    set(CMAKE_CUDA_COMPILER /usr/local/cuda/bin/nvcc CACHE FILEPATH "nvcc")
  endif()
  # The wheel's prefix goes first: with Debian's libtorch-dev installed, TorchConfig's own searches
  # (Caffe2, libtorch.so, libc10.so) would otherwise find /usr first and mix the two versions.
  get_filename_component(_trig_torch_prefix "${Torch_DIR}/../../.." ABSOLUTE)
  list(PREPEND CMAKE_PREFIX_PATH "${_trig_torch_prefix}")
  set(Caffe2_DIR "${_trig_torch_prefix}/share/cmake/Caffe2" CACHE PATH "LibTorch's Caffe2 CMake folder" FORCE)
  find_package(Torch REQUIRED PATHS "${Torch_DIR}" NO_DEFAULT_PATH)
  foreach(_trig_lib IN ITEMS TORCH_LIBRARY c10_LIBRARY)
    if(NOT ${_trig_lib} MATCHES "^${_trig_torch_prefix}/")
      message(FATAL_ERROR "trig: ${_trig_lib} is ${${_trig_lib}}, outside ${_trig_torch_prefix}: mixed LibTorch installs")
    endif()
  endforeach()
  if(NOT Torch_VERSION VERSION_EQUAL TRIG_TORCH_PIN)
    message(FATAL_ERROR "trig: ${TRIG_VENV} holds torch ${Torch_VERSION}, the project pins ${TRIG_TORCH_PIN} "
                        "(scripts/torch_version.txt); rerun scripts/install_deps.sh")
  endif()
elseif(TRIG_LIBTORCH STREQUAL "system")
  find_package(Torch REQUIRED PATHS /usr/lib/x86_64-linux-gnu/cmake/Torch /usr/share/cmake/Torch /usr/lib/cmake/Torch)
  set(TRIG_PYTHON "/usr/bin/python3" CACHE FILEPATH "Python whose torch matches the LibTorch" FORCE)
elseif(TRIG_LIBTORCH STREQUAL "custom")
  find_package(Torch REQUIRED)
  set(TRIG_PYTHON "python3" CACHE FILEPATH "Python whose torch matches the LibTorch")
else()
  message(FATAL_ERROR "trig: TRIG_LIBTORCH must be venv, system or custom (got '${TRIG_LIBTORCH}')")
endif()
if(Torch_VERSION VERSION_LESS 1.13)
  message(FATAL_ERROR "trig needs LibTorch >= 1.13 (found ${Torch_VERSION})")
endif()
if(TORCH_CUDA_LIBRARIES)
  set(TRIG_TORCH_CUDA ON)
else()
  set(TRIG_TORCH_CUDA OFF)
endif()
message(STATUS "trig: LibTorch ${Torch_VERSION} (${TRIG_LIBTORCH}, CUDA ${TRIG_TORCH_CUDA}) from ${Torch_DIR}")

# LibTorch 2.x puts its own fmt (12.x) into its include folder, which then shadows the system fmt
# that Debian's spdlog is built against (a compile error in spdlog, or worse, an ABI mismatch with
# libfmt.so). A folder holding only a link to the system fmt, searched first, gives every target the
# fmt that spdlog expects; LibTorch's headers that we include do not use fmt.
if(EXISTS "${TORCH_INSTALL_PREFIX}/include/fmt" AND EXISTS /usr/include/fmt/core.h)
  set(TRIG_FMT_OVERRIDE_DIR "${CMAKE_BINARY_DIR}/trig_fmt_override")
  file(MAKE_DIRECTORY "${TRIG_FMT_OVERRIDE_DIR}")
  file(CREATE_LINK /usr/include/fmt "${TRIG_FMT_OVERRIDE_DIR}/fmt" SYMBOLIC)
  include_directories(BEFORE "${TRIG_FMT_OVERRIDE_DIR}")
endif()

# The PyPI wheels' libtorch.so and libtorch_cpu.so carry (and export) private copies of newer
# libstdc++ pieces, std::filesystem among them. Listed before libstdc++ in a binary's needed
# libraries, they win the symbol lookup for the project's own calls, and their remove_all crashes.
# Naming libstdc++ first on every link line keeps the system's.
if(Torch_VERSION VERSION_GREATER_EQUAL 2.0)
  add_link_options("-Wl,--push-state,--no-as-needed,-lstdc++,--pop-state")
endif()
