add_library(trig_tools_common STATIC common/cli.cpp)
target_include_directories(trig_tools_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(trig_tools_common PUBLIC trig_core CLI11::CLI11)

function(trig_tool name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE trig_tools_common ${ARGN})
  target_compile_definitions(${name} PRIVATE TRIG_VERSION="${PROJECT_VERSION}")
endfunction()

trig_tool(trig_info trig_io)
trig_tool(trig_convert trig_model)
trig_tool(trig_infer trig_model)
trig_tool(trig_bench trig_data)
trig_tool(trig_synth trig_data)
trig_tool(trig_prepare trig_data)
# trig_tool(trig_eval trig_eval)  -- enabled when tools/trig_eval.cpp has a main
trig_tool(trig_export trig_model)
