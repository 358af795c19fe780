# libFuzzer targets for the file parsers (fuzz/README.md), built with -DTRIG_FUZZ=ON.
#
# Include this file right after the option() block of the top-level CMakeLists.txt, before any target
# is defined: it puts AddressSanitizer, UndefinedBehaviorSanitizer and libFuzzer's coverage
# instrumentation on everything compiled afterwards, the trig libraries included (LibTorch and the
# other dependencies stay uninstrumented). Then call trig_add_fuzz_targets() after
# add_subdirectory(trig): one executable fuzz_<name> per fuzz/fuzz_<name>.cpp, and one CTest test
# Fuzz.<name> (label fuzz) per target that fuzzes it for TRIG_FUZZ_SECONDS on its stored corpus.

if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "TRIG_FUZZ=ON needs clang with its libFuzzer runtime, but the C++ compiler is "
                      "${CMAKE_CXX_COMPILER_ID} (${CMAKE_CXX_COMPILER}). Configure a fresh build folder with "
                      "-DCMAKE_CXX_COMPILER=clang++ (see fuzz/README.md).")
endif()

include(CheckCXXSourceCompiles)
set(CMAKE_REQUIRED_FLAGS "-fsanitize=fuzzer,address,undefined")
check_cxx_source_compiles([=[
#include <cstddef>
#include <cstdint>
extern "C" int LLVMFuzzerTestOneInput(const uint8_t*, size_t) { return 0; }
]=] TRIG_HAVE_LIBFUZZER)
unset(CMAKE_REQUIRED_FLAGS)
if(NOT TRIG_HAVE_LIBFUZZER)
  message(FATAL_ERROR "${CMAKE_CXX_COMPILER} cannot link -fsanitize=fuzzer,address,undefined: install clang's runtime "
                      "libraries (Debian: libclang-rt-dev, or libclang-rt-<version>-dev for clang-<version>), then "
                      "configure a fresh build folder.")
endif()

# Everything from here on: ASan + UBSan (any UB report aborts, so libFuzzer keeps the input) and
# coverage instrumentation without libFuzzer's main(); the fuzz executables link -fsanitize=fuzzer.
add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
add_link_options(-fsanitize=address,undefined)
# e.g. vptr, should UBSan misreport the uninstrumented LibTorch / OpenCV types.
set(TRIG_FUZZ_NO_SANITIZE "" CACHE STRING "Sanitizer checks to leave out of the fuzz build (-fno-sanitize=...)")
if(TRIG_FUZZ_NO_SANITIZE)
  add_compile_options(-fno-sanitize=${TRIG_FUZZ_NO_SANITIZE})
  add_link_options(-fno-sanitize=${TRIG_FUZZ_NO_SANITIZE})
endif()

set(TRIG_FUZZ_SECONDS 5 CACHE STRING "Seconds each Fuzz.<name> CTest test fuzzes its target")

# trig_fuzz_target(<name> LIBS <trig libraries> [MAX_LEN <bytes>] [SEEDS <spec>...])
# SEEDS: extra seed files found at run time, each "<shared|source>:<folder>:<regex>": the files under
# ${TRIG_SHARED_DIR}/<folder> (shared) or the checkout's <folder> (source) whose path matches <regex>.
# Folders that do not exist are skipped (a clone has no ../shared).
function(trig_fuzz_target name)
  cmake_parse_arguments(ARG "" "MAX_LEN" "LIBS;SEEDS" ${ARGN})
  set(target fuzz_${name})
  add_executable(${target} ${PROJECT_SOURCE_DIR}/fuzz/fuzz_${name}.cpp)
  target_link_libraries(${target} PRIVATE trig_fuzz_support ${ARG_LIBS})
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
  trig_use_pch(${target})
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(trig_fuzzers ${target})

  # Settings of fuzz/run_target.cmake, shared by the CTest test and fuzz/run_all.sh.
  set(config ${CMAKE_BINARY_DIR}/fuzz/targets/${name}.cmake)
  set(text "# Written by CMake (cmake/trig_fuzz.cmake); read by fuzz/run_target.cmake.\n")
  string(APPEND text "set(CFG_NAME [==[${name}]==])\n")
  string(APPEND text "set(CFG_FUZZER [==[${CMAKE_BINARY_DIR}/fuzz/${target}]==])\n")
  string(APPEND text "set(CFG_CORPUS [==[${PROJECT_SOURCE_DIR}/fuzz/corpus/${name}]==])\n")
  string(APPEND text "set(CFG_DICT [==[${PROJECT_SOURCE_DIR}/fuzz/dicts/${name}.dict]==])\n")
  string(APPEND text "set(CFG_OUT [==[${CMAKE_BINARY_DIR}/fuzz/ci/${name}]==])\n")
  string(APPEND text "set(CFG_SHARED_DIR [==[${TRIG_SHARED_DIR}]==])\n")
  string(APPEND text "set(CFG_SOURCE_DIR [==[${PROJECT_SOURCE_DIR}]==])\n")
  string(APPEND text "set(CFG_SECONDS [==[${TRIG_FUZZ_SECONDS}]==])\n")
  string(APPEND text "set(CFG_MAX_LEN [==[${ARG_MAX_LEN}]==])\n")
  string(APPEND text "set(CFG_SEEDS")
  foreach(spec IN LISTS ARG_SEEDS)
    string(APPEND text " [==[${spec}]==]")
  endforeach()
  string(APPEND text ")\n")
  file(WRITE ${config} "${text}")

  add_test(NAME Fuzz.${name}
           COMMAND ${CMAKE_COMMAND} -DCONFIG=${config} -DFUZZER=$<TARGET_FILE:${target}>
                   -P ${PROJECT_SOURCE_DIR}/fuzz/run_target.cmake)
  set_tests_properties(Fuzz.${name} PROPERTIES LABELS fuzz)
endfunction()

function(trig_add_fuzz_targets)
  enable_testing()
  add_custom_target(trig_fuzzers)  # cmake --build <dir> --target trig_fuzzers: every fuzz_<name>
  add_library(trig_fuzz_support OBJECT ${PROJECT_SOURCE_DIR}/fuzz/fuzz_support.cpp)
  target_link_libraries(trig_fuzz_support PUBLIC trig_io ZLIB::ZLIB)
  trig_use_pch(trig_fuzz_support)
  target_compile_definitions(trig_fuzz_support PRIVATE TRIG_FUZZ_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

  trig_fuzz_target(safetensors LIBS trig_eval SEEDS "shared:golden:\\.safetensors$")
  trig_fuzz_target(torch_checkpoint LIBS trig_io SEEDS "shared:golden:\\.pth?$")
  trig_fuzz_target(pickle LIBS trig_data SEEDS "shared:fixtures:\\.pkl$")
  trig_fuzz_target(openscene_pickle LIBS trig_data SEEDS "shared:fixtures/openscene:\\.pkl$")
  trig_fuzz_target(config_yaml LIBS trig_train SEEDS "source:configs:\\.yaml$")
  trig_fuzz_target(rig_yaml LIBS trig_data)
  trig_fuzz_target(scene_json LIBS trig_data)
  trig_fuzz_target(nuscenes_json LIBS trig_data SEEDS "shared:fixtures/nuscenes:/v1\\.0-[^/]+/[a-z_]+\\.json$")
  trig_fuzz_target(kitti_calib LIBS trig_data SEEDS "shared:fixtures/kitti:/calib_[a-z_]+\\.txt$")
  trig_fuzz_target(kitti_oxts LIBS trig_data SEEDS "shared:fixtures/kitti:/oxts/data/[0-9]+\\.txt$")
  trig_fuzz_target(kitti_timestamps LIBS trig_data SEEDS "shared:fixtures/kitti:/timestamps\\.txt$")
  # The Waymo fixture segment with five camera JPEGs is 2.1 MB.
  trig_fuzz_target(waymo_tfrecord LIBS trig_data MAX_LEN 3145728 SEEDS "shared:fixtures/waymo:\\.tfrecord$")
  trig_fuzz_target(waymo_range_image LIBS trig_data)
  trig_fuzz_target(ddad_json LIBS trig_data
                   SEEDS "shared:fixtures/ddad:/(scene_dataset[^/]*|scene_[0-9]+/scene_[0-9a-f]+|calibration/[0-9a-f]+)\\.json$")
  trig_fuzz_target(npy_npz LIBS trig_data SEEDS "shared:fixtures/ddad:\\.npz$")
  trig_fuzz_target(pcd LIBS trig_data SEEDS "shared:fixtures:\\.pcd$")
  trig_fuzz_target(lidar_bin LIBS trig_data SEEDS "shared:fixtures/nuscenes:\\.pcd\\.bin$")
  trig_fuzz_target(scene_list LIBS trig_data SEEDS "source:datasets:/splits/[^/]+\\.txt$")
  trig_fuzz_target(ply LIBS trig_io)
  trig_fuzz_target(tum LIBS trig_io)
  trig_fuzz_target(colmap LIBS trig_io)
  trig_fuzz_target(depth_png LIBS trig_io SEEDS "shared:fixtures/kitti:/proj_depth/groundtruth/image_0[23]/[0-9]+\\.png$")
  trig_fuzz_target(metrics_csv LIBS trig_train_log)
  trig_fuzz_target(trainer_state_json LIBS trig_train)
endfunction()
