#!/usr/bin/env bash
# Installs what vkdps needs from Debian 12's packages. Idempotent: installs
# only what is missing, so repeated runs are quick.
#
#   scripts/install_deps.sh            to build and run vkdps (no Python)
#   scripts/install_deps.sh --python   also the Python module's build needs
#                                      (pybind11, Python's headers, numpy, and
#                                      pip, venv and wheel for `pip install .`)
#   scripts/install_deps.sh --test     the above, what the test suite, fuzzing
#                                      and the sanitizer runs need, and Mesa 25's
#                                      lavapipe beside the system's, for the
#                                      driver matrix (scripts/install_mesa_backport.sh)
set -euo pipefail

# Building and running, including `vkdps convert` of PyTorch checkpoints.
packages=(
  build-essential cmake pkg-config
  libvulkan-dev mesa-vulkan-drivers
  glslang-tools
  libeigen3-dev libopencv-dev libjpeg-dev libnanoflann-dev libcli11-dev nlohmann-json3-dev libzip-dev
)
# The Python module (python/): pybind11 and Python's headers to build it,
# numpy to use it, pip, venv, setuptools and wheel for `pip install .`.
python_packages=(
  pybind11-dev python3-dev python3-numpy
  python3-pip python3-venv python3-setuptools python3-wheel
)
# Tests only: GoogleTest, the validation layer, PyTorch as the reference the
# network and the checkpoint converter are compared with, clang for libFuzzer,
# valgrind, Debian's colmap, to check that it reads the dense workspace
# `vkdps reconstruct` writes (that test skips without it), and universal-ctags,
# which measures the functions' lengths (scripts/function_lengths.py); Slurm
# and munge, for the scale-out test on a one-node cluster it starts itself.
test_packages=(
  vulkan-validationlayers
  libgtest-dev
  python3 python3-numpy python3-torch python3-pytest
  clang libclang-rt-14-dev valgrind
  colmap universal-ctags slurm-wlm munge
)
case "${1:-}" in
  -h | --help)
    sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'
    exit 0
    ;;
  --python) packages+=("${python_packages[@]}") ;;
  --test)
    packages+=("${python_packages[@]}" "${test_packages[@]}")
    backport=1
    ;;
  "") ;;
  *)
    echo "usage: $0 [--python | --test]" >&2
    exit 2
    ;;
esac

backport=${backport:-0}
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo=sudo
  echo "vkdps: installing ${missing[*]}" >&2
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
if [ "$backport" -eq 1 ]; then
  bash "$(dirname "$0")/install_mesa_backport.sh"
fi
