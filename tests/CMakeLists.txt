add_library(trig_test_support STATIC support/shared_data.cpp support/process.cpp)
target_include_directories(trig_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(trig_test_support PUBLIC trig_core GTest::gtest)
target_compile_definitions(trig_test_support PRIVATE TRIG_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
trig_use_pch(trig_test_support)

trig_add_test_binary(trig_core_tests COMPAT
  SOURCES core/error_test.cpp core/config_test.cpp core/runtime_test.cpp core/utf8_test.cpp
  LIBS trig_core)
if(TARGET trig_info)
  add_dependencies(trig_core_tests trig_info)
  target_compile_definitions(trig_core_tests PRIVATE TRIG_INFO_EXE="$<TARGET_FILE:trig_info>"
    TRIG_CONFIGURED_TORCH_VERSION="${Torch_VERSION}" TRIG_TORCH_PIN="${TRIG_TORCH_PIN}"
    TRIG_LIBTORCH_CHOICE="${TRIG_LIBTORCH}" TRIG_TORCH_CUDA_BUILD="${TRIG_TORCH_CUDA}")
endif()
trig_add_test_binary(trig_geometry_tests
  SOURCES geometry/transform_test.cpp geometry/pose_encoding_test.cpp geometry/camera_test.cpp geometry/umeyama_test.cpp
          geometry/pose_graph_test.cpp
  LIBS trig_geometry)
trig_add_test_binary(trig_io_tests
  SOURCES io/safetensors_test.cpp io/pickle_test.cpp io/torch_checkpoint_test.cpp io/image_test.cpp io/geometry_files_test.cpp io/file_test.cpp
  LIBS trig_io)
trig_add_test_binary(trig_model_tests COMPAT
  SOURCES model/layers_test.cpp model/heads_test.cpp model/aggregator_test.cpp model/parity_test.cpp model/export_test.cpp model/part_profiler_test.cpp
          model/winograd_test.cpp model/causal_test.cpp model/onnx_export_test.cpp
  LIBS trig_onnx)
# TRIG_ONNX_PYTHON: the project's virtual environment, where scripts/install_deps.sh puts onnxruntime
# (the ONNX tests' independent runtime) in both LibTorch modes.
target_compile_definitions(trig_model_tests PRIVATE TRIG_PYTHON="${TRIG_PYTHON}" TRIG_ONNX_PYTHON="${TRIG_VENV}/bin/python")
if(TARGET trig_convert)
  add_dependencies(trig_model_tests trig_convert trig_infer_tool trig_export)
  target_compile_definitions(trig_model_tests PRIVATE TRIG_TOOLS_DIR="$<TARGET_FILE_DIR:trig_convert>")
endif()
trig_add_test_binary(trig_data_tests
  SOURCES data/prepared_test.cpp data/synth_test.cpp data/transforms_test.cpp data/augment_test.cpp data/loader_test.cpp
          data/readers_nuscenes_kitti_openscene_test.cpp data/readers_waymo_ddad_test.cpp data/infer_test.cpp data/prepare_tool_test.cpp
  LIBS trig_data)
trig_add_test_binary(trig_infer_tests
  SOURCES infer/predict_test.cpp infer/stream_test.cpp infer/stream_cli_test.cpp
  LIBS trig_infer)
if(TARGET trig_infer_tool AND TARGET trig_eval_tool)
  add_dependencies(trig_infer_tests trig_infer_tool trig_eval_tool)
  target_compile_definitions(trig_infer_tests PRIVATE TRIG_TOOLS_DIR="$<TARGET_FILE_DIR:trig_infer_tool>"
                             TRIG_VENV_PYTHON="${TRIG_VENV}/bin/python")
endif()
trig_add_test_binary(trig_eval_tests
  SOURCES eval/metrics_test.cpp eval/protocol_test.cpp eval/cli_test.cpp eval/drive_test.cpp
  LIBS trig_eval)
if(TARGET trig_infer_tool)
  add_dependencies(trig_data_tests trig_infer_tool trig_prepare)
  target_compile_definitions(trig_data_tests PRIVATE TRIG_TOOLS_DIR="$<TARGET_FILE_DIR:trig_infer_tool>")
endif()
if(TARGET trig_eval_tool)
  add_dependencies(trig_eval_tests trig_eval_tool)
  target_compile_definitions(trig_eval_tests PRIVATE TRIG_TOOLS_DIR="$<TARGET_FILE_DIR:trig_eval_tool>")
endif()
trig_add_test_binary(trig_train_tests COMPAT
  SOURCES train/losses_test.cpp train/optim_test.cpp train/trainer_test.cpp train/scalar_log_test.cpp
          train/distributed_test.cpp
  LIBS trig_train)
if(TARGET trig_train_tool)
  # trig_eval: a model trained with the rig only is scored by it (TrainerTool.RigOnly...).
  add_dependencies(trig_train_tests trig_train_tool trig_eval_tool)
  target_compile_definitions(trig_train_tests PRIVATE TRIG_TOOLS_DIR="$<TARGET_FILE_DIR:trig_train_tool>")
endif()
