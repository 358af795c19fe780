#!/usr/bin/env bash
# The slow tier of the test suite (CTest label slow): the full-size forms of the tests whose bounded
# forms run in the default tier (README, docs/benchmarks.md "CI time"):
#   SlowStream.PeakMemoryIsFlatInTheDriveLength  6 × 400 against 6 × 100 timestamps at 168×98
#   SlowTrainer.TinyModelOverfitsOneClip         120 steps on a 4-frame clip
#   SlowCausalStep.TheCacheHasAFixedSizeThatEqualsItsFormula  200 timestamps through the step path
# and the readers' throughput benchmarks (DISABLED_ in trig_data_tests, never run by CTest).
# Usage: bash scripts/test_slow.sh [BUILD_DIR]   (the build folder of the README's test command)
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${1:-build}
[[ -d "$BUILD_DIR" ]] || { echo "$0: $BUILD_DIR not found: build first (the README's test command)" >&2; exit 2; }
cmake --build "$BUILD_DIR" -j2
ctest --test-dir "$BUILD_DIR" --output-on-failure -j2 -L slow
# The DISABLED_ benchmarks of the reader tests (views per second of each reader on the fixtures).
"$BUILD_DIR/tests/trig_data_tests" --gtest_also_run_disabled_tests --gtest_filter='*DISABLED_*' 
