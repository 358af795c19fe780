cmake_minimum_required(VERSION 3.18)
project(trig VERSION 0.1.0 DESCRIPTION "Trajectory-Rig decoupled metric geometry learning" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(TRIG_BUILD_TESTS "Build the GoogleTest suites" ON)
option(TRIG_BUILD_TOOLS "Build the command-line tools" ON)
option(TRIG_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(TRIG_FUZZ "Build the libFuzzer targets in fuzz/ (clang; ASan + UBSan on everything)" OFF)
option(TRIG_USE_CCACHE "Use ccache when it is installed" ON)
set(TRIG_SHARED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared" CACHE PATH
    "Folder with golden outputs and dataset fixtures (tests skip when absent)")

if(TRIG_USE_CCACHE)
  find_program(CCACHE_PROGRAM ccache)
  if(CCACHE_PROGRAM)
    # base_dir: paths inside the checkout enter the cache key relative to it, so a second clone of
    # the project (CI's) reuses what this one compiled.
    # sloppiness: what ccache needs to cache files compiled with the precompiled header (TRIG_PCH).
    set(CMAKE_CXX_COMPILER_LAUNCHER env "CCACHE_BASEDIR=${CMAKE_CURRENT_SOURCE_DIR}"
        "CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime" "${CCACHE_PROGRAM}")
    message(STATUS "trig: using ccache (${CCACHE_PROGRAM})")
  endif()
endif()

if(TRIG_SANITIZE)
  # ASan + UBSan on everything we compile; LibTorch itself stays uninstrumented.
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(TRIG_FUZZ)
  include(cmake/trig_fuzz.cmake)  # before any target: the libraries are instrumented too
endif()

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
include(cmake/trig_pch.cmake)

# --- LibTorch --------------------------------------------------------------------------------------
# TRIG_LIBTORCH picks the LibTorch (docs/libtorch.md):
#   venv   (default) the pinned PyPI `torch` 2.x that scripts/install_deps.sh puts into TRIG_VENV
#   system Debian's libtorch-dev 1.13 (CPU)
#   custom whatever find_package(Torch) finds through Torch_DIR / CMAKE_PREFIX_PATH
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/scripts/torch_version.txt" TRIG_TORCH_PIN LIMIT_COUNT 1)
set(TRIG_LIBTORCH "venv" CACHE STRING "Which LibTorch to build against: venv, system or custom")
set_property(CACHE TRIG_LIBTORCH PROPERTY STRINGS venv system custom)
set(TRIG_VENV "${CMAKE_CURRENT_SOURCE_DIR}/.venv" CACHE PATH "Virtual environment with the pinned torch (TRIG_LIBTORCH=venv)")
include(cmake/trig_libtorch.cmake)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3.9 REQUIRED)
find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
# The ONNX exporter (trig/model/onnx_export.cpp, docs/export.md): Debian's libonnx-dev 1.12 for the
# protobuf classes, the checker and shape inference, and the protobuf it is built with.
# The stream's pose graph (trig/geometry/pose_graph.h): Debian's Ceres Solver 2.1.
find_package(Ceres 2.1 REQUIRED)
find_package(Protobuf REQUIRED)
find_package(ONNX REQUIRED CONFIG)

add_subdirectory(trig)
if(TRIG_BUILD_TOOLS)
  find_package(CLI11 REQUIRED)
  add_subdirectory(tools)
endif()
if(TRIG_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  include(GoogleTest)
  include(cmake/trig_testing.cmake)
  add_subdirectory(tests)
endif()
if(TRIG_FUZZ)
  enable_testing()  # at the top level: CTest reads the build root's test file
  trig_add_fuzz_targets()
endif()
