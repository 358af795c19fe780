#!/usr/bin/env bash
# Data loading, side by side in one run (docs/benchmarks.md "Data loading"):
#   bash scripts/bench_loader.sh [BUILD] [BEFORE_BUILD]        (defaults: build, none)
#
# For every reader on the real fixtures in ../shared/fixtures (OpenScene: synthetic JPEGs, the
# fixture has no sensor data) and for the prepared format (trig_synth scenes at 960x540 JPEG +
# 16-bit depth PNG), views/s at 1 and 2 loader workers (one intra-op thread each) through
# `trig_bench loader --repeat`, with per-stage ms/view; the same through the generic path
# (--reference: image() + depth() + to_model_input); the Python baseline
# (../shared/bench/loader_python.py, PIL + numpy, one process) in the same run; and, when
# BEFORE_BUILD is given (a build of an earlier commit), that build's disabled throughput tests, so
# "before" and "after" share the run too. trig_prepare's views/s on the nuScenes fixture, both builds.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
BEFORE=${2:-}
SHARED=${TRIG_SHARED:-$(cd .. && pwd)/shared}
F=$SHARED/fixtures
[[ -d $F ]] || { echo "$0: needs the fixtures in $F (set TRIG_SHARED)" >&2; exit 2; }
BENCH=$BUILD/tools/trig_bench
REPEAT=${REPEAT:-10}
PY=${TRIG_PYTHON:-.venv/bin/python}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

echo "# $(date -u +%Y-%m-%dT%H:%MZ) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
echo "# $($BUILD/tools/trig_info --no-blas-check | sed -n 2p)"

echo "## Python baseline (PIL + numpy, nuScenes keyframe, 1 process)"
if ! "$PY" -c "import numpy, PIL" 2>/dev/null; then
  "$PY" -m pip install -q numpy pillow || echo "(numpy/pillow not installable here: no Python baseline)"
fi
for _ in 1 2; do SHARED=$SHARED OMP_NUM_THREADS=1 "$PY" "$SHARED/bench/loader_python.py" || true; done

# KITTI official depth: frames 5..85 of the depth fixture, with the raw fixture's OXTS records
# standing in (the raw fixture has frames 0..4 only), assembled from links.
raw=$F/kitti/kitti_iterator/kitti_raw_mini/2011_09_26
drive=2011_09_26_drive_0001_sync
kd=$TMP/kitti_gt/2011_09_26
mkdir -p "$kd/$drive/oxts/data"
for f in calib_cam_to_cam.txt calib_velo_to_cam.txt calib_imu_to_velo.txt; do ln -s "$raw/$f" "$kd/$f"; done
for d in image_02 image_03 velodyne_points; do ln -s "$raw/$drive/$d" "$kd/$drive/$d"; done
for f in 0 5 25 45 65 85; do
  src=$(printf '%010d.txt' $((f < 4 ? f : 4)))
  cp "$raw/$drive/oxts/data/$src" "$kd/$drive/oxts/data/$(printf '%010d.txt' "$f")"
done

# The prepared format: 2 synthetic scenes x 16 frames x 6 cameras at 960x540 JPEG + depth PNG.
"$BUILD/tools/trig_synth" --threads 2 --log-level warn --output "$TMP/prepared" --scenes 2 --frames 16 --width 960 \
  --height 540 --image-format jpg --no-shadows

cases=(
  "nuscenes|$REPEAT|--type nuscenes --root $F/nuscenes/ros2_bevfusion_demo/data/nuscenes --frames 1 --reader-option allow_trimmed_tables=true"
  "kitti_velodyne|$REPEAT|--type kitti --root $F/kitti/kitti_iterator/kitti_raw_mini --frames 1 --reader-option frames=0,1,2,3,4"
  "kitti_official_depth|$REPEAT|--type kitti --root $TMP/kitti_gt --frames 1 --reader-option frames=5,25,45,65,85 --reader-option depth_root=$F/kitti/kitti_iterator/kitti_depth_mini"
  "waymo|$REPEAT|--type waymo --root $F/waymo/waymo-open-dataset/src/waymo_open_dataset/utils/testdata --frames 1 --reader-option frame_step=1"
  "ddad|$REPEAT|--type ddad --root $F/ddad/dgp/tests/data/dgp/test_scene --frames 1 --reader-option frame_step=1 --reader-option missing_cameras=skip_scene"
  "prepared|2|--type prepared --root $TMP/prepared --frames 4"
)
echo "## trig_bench loader (--repeat N after one warm-up pass; 1 intra-op thread)"
for c in "${cases[@]}"; do
  IFS='|' read -r name repeat rest <<<"$c"
  read -r -a args <<<"$rest"
  for path in "" --reference; do
    for w in 1 2; do
      echo "### $name workers=$w ${path:-model_view}"
      "$BENCH" --threads 1 --log-level warn loader "${args[@]}" --workers "$w" --repeat "$repeat" $path
    done
  done
done

echo "## Throughput tests (OpenScene synthetic; every reader in the disabled tests), this build"
TRIG_SHARED_DIR=$SHARED "$BUILD/tests/trig_data_tests" --gtest_also_run_disabled_tests --gtest_filter='*ViewsPerSecond*:*DISABLED_Throughput*' 2>&1 |
  grep -E '^\[bench\]|views/s' || true
if [[ -n $BEFORE ]]; then
  echo "## Throughput tests, before ($BEFORE: $(git -C "$BEFORE" log --oneline -1 2>/dev/null || echo '?'))"
  TRIG_SHARED_DIR=$SHARED "$BEFORE/build/tests/trig_data_tests" --gtest_also_run_disabled_tests --gtest_filter='*ViewsPerSecond*:*DISABLED_Throughput*' 2>&1 |
    grep -E '^\[bench\]|views/s' || true
  echo "## prepared format, before: trig_bench loader (one pass)"
  "$BEFORE/build/tools/trig_bench" --threads 1 --log-level warn loader --type prepared --root "$TMP/prepared" --frames 4 --workers 1
  "$BEFORE/build/tools/trig_bench" --threads 1 --log-level warn loader --type prepared --root "$TMP/prepared" --frames 4 --workers 2
fi

echo "## trig_prepare, nuScenes fixture -> 960-wide JPEG + depth PNG (views/s from its log)"
for b in "$BUILD" ${BEFORE:+"$BEFORE/build"}; do
  for run in 1 2 3; do
    rm -rf "$TMP/prep_out"
    "$b/tools/trig_prepare" --threads 2 --dataset nuscenes --root "$F/nuscenes/ros2_bevfusion_demo/data/nuscenes" \
      --reader-option allow_trimmed_tables=true --output "$TMP/prep_out" 2>&1 | grep -o '([0-9.]* views/s)' | sed "s#^#$b run $run: #"
  done
done
