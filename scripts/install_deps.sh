#!/usr/bin/env bash
# Installs every build and runtime dependency of TRIG from Debian 12 (bookworm) packages, in one
# apt-get install. Safe to rerun. Runs apt through sudo when not root.
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build ccache git pkg-config
  # LibTorch 1.13 (CPU) and a fast BLAS for it: without OpenBLAS, Debian's libtorch uses the
  # reference BLAS and matrix products run ~20x slower (DESIGN §3).
  libtorch-dev libopenblas0-pthread
  # libraries
  libeigen3-dev libopencv-dev libyaml-cpp-dev libspdlog-dev libcli11-dev nlohmann-json3-dev
  libnanoflann-dev libgloo-dev zlib1g-dev libzip-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # Python PyTorch: the export test loads trig_export files with torch.jit.load
  python3-torch
)

echo "install_deps: apt-get update"
$SUDO apt-get update -q
echo "install_deps: installing ${#PACKAGES[@]} packages"
$SUDO apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
echo "install_deps: done"
