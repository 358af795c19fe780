# Fuzzes one target for a while on its stored corpus (the CTest tests Fuzz.<name>, and fuzz/run_all.sh):
#
#   cmake -DCONFIG=<build>/fuzz/targets/<name>.cmake [-DFUZZER=<path>] [-DTIME=<seconds>] [-DRUNS=<n>]
#         [-DOUT=<dir>] [-DKEEP=1] -P fuzz/run_target.cmake
#
# RUNS stops the run after that many executions when it comes before TIME (the long run: 1M or 10 min).
#
# OUT (default <build>/fuzz/ci/<name>) receives corpus/ (the inputs libFuzzer adds: the first corpus
# folder is the one it writes to, so the checkout's fuzz/corpus/<name> is only read), seeds/ (the
# seed files found in ../shared and the checkout), findings/ (crash-*, leak-*, timeout-*, oom-*,
# slow-unit-*) and fuzz.log. OUT is emptied first unless KEEP is set. $TRIG_FUZZ_EXTRA_SEEDS/<name>,
# when it exists, is one more seed folder (e.g. files the tests wrote). Fails when libFuzzer reports
# anything.

if(NOT CONFIG)
  message(FATAL_ERROR "usage: cmake -DCONFIG=<build>/fuzz/targets/<name>.cmake [-DTIME=s] [-DOUT=dir] [-DKEEP=1] -P run_target.cmake")
endif()
include(${CONFIG})
if(NOT FUZZER)
  set(FUZZER ${CFG_FUZZER})
endif()
if(NOT TIME)
  set(TIME ${CFG_SECONDS})
endif()
if(NOT OUT)
  set(OUT ${CFG_OUT})
endif()
get_filename_component(OUT ${OUT} ABSOLUTE)
# libFuzzer's own default for -max_len: the largest seed, at most 1 MiB; larger seeds would be cut.
set(max_seed 1048576)
if(CFG_MAX_LEN)
  set(max_seed ${CFG_MAX_LEN})
endif()

if(NOT KEEP)
  file(REMOVE_RECURSE ${OUT})
endif()
file(MAKE_DIRECTORY ${OUT}/corpus ${OUT}/findings)
file(REMOVE_RECURSE ${OUT}/seeds)
file(MAKE_DIRECTORY ${OUT}/seeds)

# Seed files from ../shared and the checkout, each copied into its own folder (names repeat).
set(seed_count 0)
foreach(spec IN LISTS CFG_SEEDS)
  if(NOT spec MATCHES "^(shared|source):([^:]*):(.*)$")
    message(FATAL_ERROR "bad seed spec '${spec}' (expected shared|source:<folder>:<regex>)")
  endif()
  set(root ${CFG_SHARED_DIR})
  if(CMAKE_MATCH_1 STREQUAL "source")
    set(root ${CFG_SOURCE_DIR})
  endif()
  set(folder ${root}/${CMAKE_MATCH_2})
  set(regex "${CMAKE_MATCH_3}")
  if(NOT IS_DIRECTORY ${folder})
    continue()
  endif()
  file(GLOB_RECURSE files LIST_DIRECTORIES false ${folder}/*)
  list(FILTER files INCLUDE REGEX "${regex}")
  foreach(f IN LISTS files)
    file(SIZE ${f} bytes)
    if(bytes GREATER max_seed)
      continue()
    endif()
    string(MD5 key "${f}")
    file(COPY ${f} DESTINATION ${OUT}/seeds/${key})
    math(EXPR seed_count "${seed_count} + 1")
  endforeach()
endforeach()

set(corpora ${OUT}/corpus)
if(IS_DIRECTORY ${CFG_CORPUS})
  list(APPEND corpora ${CFG_CORPUS})
endif()
list(APPEND corpora ${OUT}/seeds)
if(DEFINED ENV{TRIG_FUZZ_EXTRA_SEEDS} AND IS_DIRECTORY "$ENV{TRIG_FUZZ_EXTRA_SEEDS}/${CFG_NAME}")
  list(APPEND corpora "$ENV{TRIG_FUZZ_EXTRA_SEEDS}/${CFG_NAME}")
endif()
set(options -max_total_time=${TIME} -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 -print_final_stats=1
            -artifact_prefix=${OUT}/findings/)
if(RUNS)
  list(APPEND options -runs=${RUNS})
endif()
if(CFG_MAX_LEN)
  list(APPEND options -max_len=${CFG_MAX_LEN})
endif()
if(EXISTS ${CFG_DICT})
  list(APPEND options -dict=${CFG_DICT})
endif()
if(NOT DEFINED ENV{UBSAN_OPTIONS})
  set(ENV{UBSAN_OPTIONS} "print_stacktrace=1")
endif()
if(NOT DEFINED ENV{TRIG_FUZZ_SOURCE_DIR})
  set(ENV{TRIG_FUZZ_SOURCE_DIR} ${CFG_SOURCE_DIR})
endif()

message(STATUS "fuzz_${CFG_NAME}: ${TIME} s on ${CFG_CORPUS} + ${seed_count} seed files; output in ${OUT}")
execute_process(COMMAND ${FUZZER} ${options} ${corpora}
                RESULT_VARIABLE rc
                OUTPUT_FILE ${OUT}/fuzz.log
                ERROR_FILE ${OUT}/fuzz.log)

# The log is read as one string: file(STRINGS) would make a list of it, and a line with an unbalanced
# '[' (libFuzzer prints address ranges as "[0x..., 0x...)") merges the rest of the log into one
# element, so the tail below once showed the log's start and not the report at its end.
file(READ ${OUT}/fuzz.log log)
set(executions "?")
if(log MATCHES "stat::number_of_executed_units: *([0-9]+)")
  set(executions ${CMAKE_MATCH_1})
endif()
string(REGEX MATCHALL "cov: [0-9]+ ft: [0-9]+" coverage_lines "${log}")
set(coverage "")
list(POP_BACK coverage_lines coverage)
file(GLOB findings ${OUT}/findings/*)
list(LENGTH findings finding_count)
message(STATUS "fuzz_${CFG_NAME}: ${executions} executions, ${coverage}, ${finding_count} finding(s)")

if(NOT rc STREQUAL "0" OR finding_count GREATER 0)
  # The end of the log holds the report (sanitizer trace, invariant message).
  string(LENGTH "${log}" log_chars)
  set(first 0)
  if(log_chars GREATER 8000)
    math(EXPR first "${log_chars} - 8000")
  endif()
  string(SUBSTRING "${log}" ${first} -1 tail)
  # Each finding of up to 4 KiB is printed as hex, so that one found on a CI machine (random seed) can
  # be rebuilt anywhere: echo <hex> | xxd -r -p > input, then run the target on it.
  set(found "")
  foreach(f IN LISTS findings)
    file(SIZE ${f} bytes)
    string(APPEND found "\n  ${f} (${bytes} bytes)")
    if(bytes LESS_EQUAL 4096)
      file(READ ${f} hex HEX)
      string(APPEND found "\n    hex: ${hex}")
    endif()
  endforeach()
  message(FATAL_ERROR "fuzz_${CFG_NAME} failed (exit ${rc}); the end of ${OUT}/fuzz.log:\n${tail}\n"
                      "findings (reproduce with: ${FUZZER} <file>):${found}")
endif()
