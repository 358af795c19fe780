# One GoogleTest binary per library folder. CTest labels follow the test suite's name:
#   Parity*  -> parity (golden outputs in ${TRIG_SHARED_DIR}/golden)
#   Data*    -> data   (real dataset fixtures in ${TRIG_SHARED_DIR}/fixtures)
#   Slow*    -> slow
#   Gpu*     -> gpu
#   anything else -> unit
# Labels are set at ctest time (after gtest discovery) by trig_test_labels.cmake, so this works with
# every CMake >= 3.18 (gtest_discover_tests' TEST_FILTER needs 3.22).
function(trig_add_test_binary name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} trig_test_support GTest::gtest GTest::gtest_main)
  trig_use_pch(${name})
  gtest_discover_tests(${name}
    DISCOVERY_TIMEOUT 120
    PROPERTIES ENVIRONMENT "TRIG_SHARED_DIR=${TRIG_SHARED_DIR}"
    TEST_LIST ${name}_TESTS)
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES
               "${CMAKE_CURRENT_BINARY_DIR}/${name}_labels.cmake")
  file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/${name}_labels.cmake"
       "set(TRIG_TEST_LIST \"\${${name}_TESTS}\")\ninclude(\"${PROJECT_SOURCE_DIR}/cmake/trig_test_labels.cmake\")\n")
endfunction()
