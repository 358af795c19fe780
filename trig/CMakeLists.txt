# One static library per folder; dependency direction core <- geometry <- io <- model <- data <- infer <- eval <- train.
function(trig_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_LIBS;PRIVATE_LIBS" ${ARGN})
  add_library(${name} STATIC ${ARG_SOURCES})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PUBLIC ${ARG_PUBLIC_LIBS} PRIVATE ${ARG_PRIVATE_LIBS})
  trig_use_pch(${name})
endfunction()

trig_library(trig_core
  SOURCES core/error.cpp core/stats.cpp core/log.cpp core/runtime.cpp core/config.cpp core/profiling.cpp core/record_inputs.cpp
  PUBLIC_LIBS ${TORCH_LIBRARIES} spdlog::spdlog yaml-cpp Threads::Threads)
target_compile_options(trig_core PUBLIC ${TORCH_CXX_FLAGS})
# Debian's yaml-cpp config exports the include dir through a variable, not the target.
target_include_directories(trig_core PUBLIC ${YAML_CPP_INCLUDE_DIR})
# RecordFunction::inputs() with the release library's layout, in a Debug build too (record_inputs.cpp).
set_source_files_properties(core/record_inputs.cpp PROPERTIES COMPILE_DEFINITIONS NDEBUG SKIP_PRECOMPILE_HEADERS ON)

trig_library(trig_geometry
  SOURCES geometry/transform.cpp geometry/pose_encoding.cpp geometry/camera.cpp geometry/umeyama.cpp geometry/odometry_drift.cpp
          geometry/pose_graph.cpp
  PUBLIC_LIBS trig_core Eigen3::Eigen PRIVATE_LIBS Ceres::ceres)

trig_library(trig_io
  SOURCES io/file.cpp io/json.cpp io/safetensors.cpp io/pickle.cpp io/torch_checkpoint.cpp io/image.cpp io/resample.cpp io/geometry_files.cpp io/colormap.cpp io/plot.cpp io/stream_files.cpp
  PUBLIC_LIBS trig_geometry nlohmann_json::nlohmann_json ${OpenCV_LIBS} PRIVATE_LIBS PkgConfig::LIBZIP)
target_include_directories(trig_io PUBLIC ${OpenCV_INCLUDE_DIRS})

trig_library(trig_model
  SOURCES model/layers.cpp model/dinov2.cpp model/aggregator.cpp model/pose_prior.cpp model/camera_head.cpp
          model/dpt_head.cpp model/trig_model.cpp model/weights.cpp model/export.cpp model/winograd.cpp
  PUBLIC_LIBS trig_io)

# at::parallel_for is a header template over OpenMP: without OpenMP the Winograd kernel would run on
# one thread. The kernel must join LibTorch's own OpenMP runtime, not start a second one, so it links
# the libgomp that LibTorch ships where there is one (the PyPI wheel's libgomp.so.1, the official
# zip's hashed libgomp-*.so.1), else the compiler's (Debian's LibTorch uses the system libgomp).
# Other compilers build it without OpenMP, serially.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  find_package(OpenMP COMPONENTS CXX)
  if(OpenMP_CXX_FOUND)
    separate_arguments(trig_openmp_flags UNIX_COMMAND "${OpenMP_CXX_FLAGS}")
    # Its own flags (OpenMP defines _OPENMP), so not the shared precompiled header.
    set_source_files_properties(model/winograd.cpp PROPERTIES COMPILE_OPTIONS "${trig_openmp_flags}" SKIP_PRECOMPILE_HEADERS ON)
    file(GLOB trig_torch_gomp "${TORCH_INSTALL_PREFIX}/lib/libgomp*.so*")
    if(trig_torch_gomp)
      list(GET trig_torch_gomp 0 trig_torch_gomp)
      target_link_libraries(trig_model PRIVATE "${trig_torch_gomp}" Threads::Threads)
    else()
      target_link_libraries(trig_model PRIVATE ${OpenMP_CXX_LIBRARIES})
    endif()
  endif()
endif()
target_link_libraries(trig_model PRIVATE ${CMAKE_DL_LIBS})  # winograd.cpp looks up OpenBLAS's thread setting

# The ONNX exporter, a library of its own: only trig_export and its tests link ONNX and protobuf.
trig_library(trig_onnx
  SOURCES model/onnx_export.cpp
  PUBLIC_LIBS trig_model PRIVATE_LIBS onnx onnx_proto ${Protobuf_LIBRARY})
# (The library by its path: the wheel's Torch config defines a protobuf::libprotobuf target of its own,
# without a library, which ONNX's target would otherwise link.)
# The wheel's include folder carries its own, older protobuf headers (3.13), which would shadow the
# protobuf that Debian's ONNX is built with (3.21; FindProtobuf may even report the wheel's): a folder
# holding only a link to the headers beside ONNX's is searched first (as for fmt,
# cmake/trig_libtorch.cmake). No LibTorch header that the exporter includes uses protobuf.
# (ONNXConfig's ONNX_INCLUDE_DIRS is wrong on Debian's multiarch layout; the target's is right.)
get_target_property(trig_onnx_includes onnx INTERFACE_INCLUDE_DIRECTORIES)
find_path(TRIG_PROTOBUF_INCLUDE google/protobuf/message.h PATHS ${trig_onnx_includes} NO_DEFAULT_PATH)
if(EXISTS "${TORCH_INSTALL_PREFIX}/include/google/protobuf" AND TRIG_PROTOBUF_INCLUDE)
  set(trig_protobuf_override "${CMAKE_BINARY_DIR}/trig_protobuf_override")
  file(REMOVE_RECURSE "${trig_protobuf_override}")
  file(MAKE_DIRECTORY "${trig_protobuf_override}")
  file(CREATE_LINK "${TRIG_PROTOBUF_INCLUDE}/google" "${trig_protobuf_override}/google" SYMBOLIC)
  target_include_directories(trig_onnx BEFORE PRIVATE "${trig_protobuf_override}")
endif()

trig_library(trig_data
  SOURCES data/scene.cpp data/prepared.cpp data/synth.cpp data/transforms.cpp data/augment.cpp data/sampler.cpp data/loader.cpp
          data/lidar.cpp data/pipeline.cpp data/rig_folder.cpp data/datasets/reader_support.cpp data/datasets/nuscenes.cpp data/datasets/kitti.cpp data/datasets/openscene.cpp
          data/datasets/waymo.cpp data/datasets/ddad.cpp
  PUBLIC_LIBS trig_model PRIVATE_LIBS ZLIB::ZLIB PkgConfig::LIBZIP)

# The prediction paths (one clip; the chunked stream over a drive) and their writers (DESIGN §4.1, §6).
trig_library(trig_infer
  SOURCES infer/prediction.cpp infer/predict.cpp infer/stream_plan.cpp infer/segment_predictor.cpp infer/stream.cpp
          infer/drive_writer.cpp
  PUBLIC_LIBS trig_data)

find_package(nanoflann REQUIRED)
trig_library(trig_eval
  SOURCES eval/metrics.cpp eval/protocol.cpp eval/report.cpp eval/drive.cpp
  PUBLIC_LIBS trig_infer nanoflann::nanoflann)

# Scalar logs (CSV, TensorBoard events, loss plot): no LibTorch headers, so it compiles fast.
trig_library(trig_train_log
  SOURCES train/scalar_log.cpp
  PUBLIC_LIBS trig_io)

# Distributed training on c10d. ProcessGroupGloo needs gloo's headers (libgloo-dev; CPU ranks use the
# store backend without them); ProcessGroupNCCL needs a CUDA LibTorch and the matching nccl.h. Without
# NCCL, a multi-process CUDA run fails with a clear error (never a fall-back through the CPU).
trig_library(trig_train_dist
  SOURCES train/distributed.cpp
  PUBLIC_LIBS trig_core)
find_path(TRIG_C10D_INCLUDE_DIR torch/csrc/distributed/c10d/ProcessGroupGloo.hpp HINTS ${TORCH_INCLUDE_DIRS})
# Gloo's headers must be those LibTorch was built with: Debian's libgloo-dev (2022) matches 1.13 but
# not 2.x, whose PyPI wheels ship no gloo headers at all. Without them, CPU ranks talk through the
# store backend (distributed.cpp).
if(Torch_VERSION VERSION_LESS 2.0)
  find_path(TRIG_GLOO_INCLUDE_DIR gloo/context.h HINTS ${TORCH_INCLUDE_DIRS})
else()
  find_path(TRIG_GLOO_INCLUDE_DIR gloo/context.h PATHS ${TORCH_INCLUDE_DIRS} NO_DEFAULT_PATH)
endif()
if(TRIG_C10D_INCLUDE_DIR AND TRIG_GLOO_INCLUDE_DIR)
  target_compile_definitions(trig_train_dist PRIVATE USE_C10D_GLOO TRIG_WITH_C10D_GLOO)
  target_include_directories(trig_train_dist PRIVATE ${TRIG_GLOO_INCLUDE_DIR})
  message(STATUS "trig: distributed training with ProcessGroupGloo")
endif()
if(TORCH_CUDA_LIBRARIES AND TRIG_C10D_INCLUDE_DIR)
  # nccl.h must be the header of the libnccl that libtorch_cuda loads: for the PyPI wheel that is its
  # own nvidia-nccl package (site-packages/nvidia/nccl), so it is searched first and alone; the CUDA
  # toolkit's or $NCCL_ROOT's header only for a LibTorch without one (trig_info prints both versions).
  get_filename_component(_trig_site_packages "${Torch_DIR}/../../../.." ABSOLUTE)
  find_path(TRIG_NCCL_INCLUDE_DIR nccl.h PATHS "${_trig_site_packages}/nvidia/nccl/include" NO_DEFAULT_PATH)
  if(NOT TRIG_NCCL_INCLUDE_DIR AND NOT EXISTS "${_trig_site_packages}/nvidia/nccl")
    find_path(TRIG_NCCL_INCLUDE_DIR nccl.h HINTS ${TORCH_INCLUDE_DIRS} ${CUDAToolkit_INCLUDE_DIRS} ENV NCCL_ROOT
              PATH_SUFFIXES include)
  endif()
  if(TRIG_NCCL_INCLUDE_DIR)
    target_compile_definitions(trig_train_dist PRIVATE USE_C10D_NCCL TRIG_WITH_C10D_NCCL)
    target_include_directories(trig_train_dist PRIVATE ${TRIG_NCCL_INCLUDE_DIR})
    message(STATUS "trig: distributed training with ProcessGroupNCCL (nccl.h from ${TRIG_NCCL_INCLUDE_DIR})")
  else()
    message(WARNING "trig: a CUDA LibTorch without nccl.h: multi-process CUDA training will refuse to start "
                    "(install the nvidia-nccl package LibTorch was built with, or set NCCL_ROOT)")
  endif()
endif()
trig_library(trig_train
  SOURCES train/losses.cpp train/optim.cpp train/checkpoint.cpp train/trainer.cpp
  PUBLIC_LIBS trig_eval trig_train_log trig_train_dist)
