#!/usr/bin/env bash
# Installs what vkdps needs to build, run and test, from Debian 12's packages.
# Idempotent: installs only what is missing, so repeated runs are quick.
set -euo pipefail

packages=(
  build-essential cmake pkg-config
  libvulkan-dev mesa-vulkan-drivers vulkan-validationlayers vulkan-tools
  glslang-tools spirv-tools
  libeigen3-dev libopencv-dev libstb-dev libcli11-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  python3 python3-numpy python3-torch
  clang libclang-rt-14-dev valgrind
)
# --test adds what only the test suite uses: Debian's colmap, to check that it
# reads the dense workspace `vkdps reconstruct` writes (the test skips without it).
if [ "${1:-}" = "--test" ]; then
  packages+=(colmap)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
sudo=""
[ "$(id -u)" -eq 0 ] || sudo=sudo
echo "vkdps: installing ${missing[*]}" >&2
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
