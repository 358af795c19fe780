#!/usr/bin/env bash
# Installs every build and runtime dependency of TRIG:
#   1. Debian 12 (bookworm) packages, in one apt-get install: toolchain, Eigen, OpenCV, yaml-cpp, spdlog,
#      CLI11, GoogleTest, ... and Debian's LibTorch 1.13 (the -DTRIG_LIBTORCH=system build);
#   2. the pinned PyPI `torch` (scripts/torch_version.txt) into the project-local virtual environment
#      .venv (or $TRIG_VENV): its wheel carries a complete LibTorch 2.x for C++ (CUDA build), which a
#      plain `cmake -S . -B build` finds there (docs/libtorch.md); and the pinned `onnxruntime`, the
#      independent runtime that the ONNX export's tests and benchmark run files in (docs/export.md).
# Safe to rerun: with everything present it only checks, downloads nothing and takes seconds.
# Runs apt through sudo when not root. TRIG_PYTHON picks the Python that creates the venv.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
VENV="${TRIG_VENV:-$ROOT/.venv}"
TORCH_VERSION="$(head -n1 "$ROOT/scripts/torch_version.txt")"
ORT_VERSION=1.32.0  # onnxruntime: opset 17 and IR 8 files, CPU wheel for CPython 3.11

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build ccache git pkg-config python3 python3-venv
  # Debian's LibTorch 1.13 (CPU) and a fast BLAS for it: without OpenBLAS, Debian's libtorch uses the
  # reference BLAS and matrix products run ~20x slower (DESIGN §3).
  libtorch-dev libopenblas0-pthread
  # libraries
  libeigen3-dev libopencv-dev libyaml-cpp-dev libspdlog-dev libcli11-dev nlohmann-json3-dev
  libnanoflann-dev libgloo-dev zlib1g-dev libzip-dev
  # the stream's pose graph over drifting odometry (trig/geometry/pose_graph.h)
  libceres-dev
  # the ONNX exporter: ONNX 1.12's protobuf classes, checker and shape inference (docs/export.md)
  libonnx-dev libprotobuf-dev protobuf-compiler
  # tests and benchmarks; clang with its sanitizer and libFuzzer runtimes for the fuzz build (fuzz/)
  libgtest-dev libgmock-dev libbenchmark-dev clang libclang-rt-dev
  # Python PyTorch 1.13: the 1.13 build's export test loads trig_export files with torch.jit.load
  python3-torch
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then missing+=("$p"); fi
done
if [ "${#missing[@]}" -eq 0 ]; then
  echo "install_deps: all ${#PACKAGES[@]} Debian packages are installed"
else
  echo "install_deps: apt-get update"
  $SUDO apt-get update -q
  echo "install_deps: installing ${#missing[@]} Debian packages: ${missing[*]}"
  $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# The wheel's version is read from its dist-info folder: importing torch to ask takes seconds.
has_torch() {
  compgen -G "$VENV/lib/python3*/site-packages/torch-${TORCH_VERSION}.dist-info" > /dev/null &&
    compgen -G "$VENV/lib/python3*/site-packages/torch/share/cmake/Torch/TorchConfig.cmake" > /dev/null &&
    compgen -G "$VENV/lib/python3*/site-packages/onnxruntime-${ORT_VERSION}.dist-info" > /dev/null
}
# The wheels are kept in a cache of their own, so that another checkout (CI's clone) installs from
# disk: downloading torch with its CUDA libraries is about 3 GB.
WHEELS="${TRIG_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/trig/wheels}"
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check)
if has_torch; then
  echo "install_deps: torch ${TORCH_VERSION} and onnxruntime ${ORT_VERSION} are in ${VENV}"
else
  PYTHON="${TRIG_PYTHON:-python3}"
  if [ ! -x "$VENV/bin/python" ]; then
    echo "install_deps: creating the virtual environment ${VENV} ($("$PYTHON" --version 2>&1))"
    "$PYTHON" -m venv "$VENV"
  fi
  REQS=("torch==${TORCH_VERSION}" numpy "onnxruntime==${ORT_VERSION}")
  if ! "${PIP[@]}" download -q --no-index --find-links "$WHEELS" -d "$WHEELS" "${REQS[@]}" > /dev/null 2>&1; then
    echo "install_deps: downloading torch==${TORCH_VERSION} (LibTorch ${TORCH_VERSION} with CUDA, about 3 GB) and onnxruntime into ${WHEELS}"
    mkdir -p "$WHEELS"
    "${PIP[@]}" download --progress-bar off -d "$WHEELS" "${REQS[@]}"
  fi
  echo "install_deps: installing torch==${TORCH_VERSION} and onnxruntime==${ORT_VERSION} from ${WHEELS} into ${VENV}"
  "${PIP[@]}" install -q --no-index --find-links "$WHEELS" "${REQS[@]}"
  has_torch || { echo "install_deps: torch ${TORCH_VERSION} or onnxruntime ${ORT_VERSION} did not install into ${VENV}" >&2; exit 1; }
fi
# Optional, also into an existing .venv: Pillow for the figures (scripts/*figures.py); the scripts skip their figures without it.
if ! "$VENV/bin/python" -c "import PIL" 2>/dev/null; then
  { "${PIP[@]}" download -q -d "$WHEELS" pillow > /dev/null 2>&1 || true; } &&
    "${PIP[@]}" install -q --no-index --find-links "$WHEELS" pillow > /dev/null 2>&1 ||
    echo "install_deps: Pillow not installed (optional: the figures of scripts/*figures.py are skipped)"
fi
# Optional: viser (pinned) for the drive viewer, scripts/view_drive.py and its test (docs/viewer.md).
if ! "$VENV/bin/python" -c "import sys, viser; sys.exit(viser.__version__ != '1.1.1')" 2>/dev/null; then
  { "${PIP[@]}" download -q -d "$WHEELS" "viser==1.1.1" > /dev/null 2>&1 || true; } &&
    "${PIP[@]}" install -q --no-index --find-links "$WHEELS" "viser==1.1.1" > /dev/null 2>&1 ||
    echo "install_deps: viser not installed (optional: scripts/view_drive.py and tests/python/test_view_drive.py need it)"
fi
echo "install_deps: done (configure with: cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release)"
