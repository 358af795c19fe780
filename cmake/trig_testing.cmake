# One GoogleTest binary per library folder, and one CTest test per GoogleTest *suite* of it (running
# `binary --gtest_filter=Suite.*`): a process start loads LibTorch (about 0.7 s here), which a test per
# process would pay ~400 times a run (docs/benchmarks.md, "CI time"). CTest labels follow the suite:
#   Parity*  -> parity (golden outputs in ${TRIG_SHARED_DIR}/golden)
#   Data*    -> data   (real dataset fixtures in ${TRIG_SHARED_DIR}/fixtures)
#   Slow*    -> slow   (the slow tier: scripts/test_slow.sh; the README's command leaves it out)
#   Gpu*     -> gpu
#   anything else -> unit
# and every suite of a binary declared COMPAT also gets the label compat: the binaries whose code
# differs between LibTorch versions (compat layer, attention kernels, Gloo, OpenBLAS), which the second
# LibTorch leg of CI builds and runs (docs/libtorch.md).
# The suites are listed after each build (POST_BUILD, cmake/trig_discover_suites.cmake) into
# <binary>_suites.cmake, which CTest includes; a binary not built shows as <binary>_NOT_BUILT.
function(trig_add_test_binary name)
  cmake_parse_arguments(ARG "COMPAT" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} trig_test_support GTest::gtest GTest::gtest_main)
  trig_use_pch(${name})
  set(suites "${CMAKE_CURRENT_BINARY_DIR}/${name}_suites.cmake")
  set(compat OFF)
  if(ARG_COMPAT)
    set(compat ON)
  endif()
  add_custom_command(TARGET ${name} POST_BUILD
    COMMAND "${CMAKE_COMMAND}" "-DEXE=$<TARGET_FILE:${name}>" "-DOUT=${suites}" "-DCOMPAT=${compat}"
            "-DWORKDIR=${CMAKE_CURRENT_BINARY_DIR}" "-DSHARED_DIR=${TRIG_SHARED_DIR}"
            -P "${PROJECT_SOURCE_DIR}/cmake/trig_discover_suites.cmake"
    BYPRODUCTS "${suites}"
    VERBATIM)
  set(include "${CMAKE_CURRENT_BINARY_DIR}/${name}_include.cmake")
  file(WRITE "${include}"
       "if(EXISTS \"${suites}\")\n  include(\"${suites}\")\nelse()\n  add_test(${name}_NOT_BUILT ${name}_NOT_BUILT)\nendif()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES "${include}")
endfunction()
