#!/usr/bin/env bash
# Each method from the command line on the Vulkan driver and vector width the environment
# selects (tests/CMakeLists.txt runs it once per driver and width of the matrix):
#  - classic and PatchMatch on the DeMoN sample at its full size, scored against its ground
#    truth (abs_rel within 0.16 and 0.14: 0.143 and 0.120 on Mesa 22.3);
#  - DPSNet with random weights at 320 x 240, whose depth must match the same run on the
#    system's default driver (abs_rel within 1e-4 of it, over every pixel).
#   tests/driver_smoke.sh VKDPS_CLI SCENE WEIGHTS OUTDIR
set -euo pipefail
cli=$1 scene=$2 weights=$3 out=$4
rm -rf "$out"
mkdir -p "$out"

fail() {
  echo "driver_smoke: $*" >&2
  exit 1
}

# Runs the CLI and checks that it ran on the vector width the environment asks for.
run() {
  local log=$1
  shift
  "$cli" run "$@" 2>&1 | tee "$log"
  if [ -n "${VKDPS_TEST_VECTOR_WIDTH:-}" ] && ! grep -q "${VKDPS_TEST_VECTOR_WIDTH} bits" "$log"; then
    fail "the run did not use ${VKDPS_TEST_VECTOR_WIDTH}-bit vectors (see $log)"
  fi
}

# abs_rel of depth map $1 against $2, at most $3; further arguments go to `vkdps eval`.
check_abs_rel() {
  local value
  value=$("$cli" eval "$1" "$2" "${@:4}" | awk '$1 == "abs_rel" { print $2 }')
  [ -n "$value" ] || fail "no abs_rel for $1"
  echo "driver_smoke: $1 against $2: abs_rel $value (bound $3)"
  awk -v v="$value" -v bound="$3" 'BEGIN { exit !(v <= bound) }' || fail "abs_rel $value exceeds $3"
}

run "$out/classic.log" "$scene" -o "$out/classic" --method classic
check_abs_rel "$out/classic/depth.npy" "$scene/0000.npy" 0.16
run "$out/patchmatch.log" "$scene" -o "$out/patchmatch" --method patchmatch
check_abs_rel "$out/patchmatch/depth.npy" "$scene/0000.npy" 0.14
run "$out/dpsnet.log" "$scene" -o "$out/dpsnet" --weights "$weights" --size 320x240
env -u VK_DRIVER_FILES -u VK_ICD_FILENAMES -u LD_LIBRARY_PATH -u LP_NATIVE_VECTOR_WIDTH \
  "$cli" run "$scene" -o "$out/dpsnet_default" --weights "$weights" --size 320x240 >"$out/dpsnet_default.log" 2>&1 ||
  fail "DPSNet on the default driver failed (see $out/dpsnet_default.log)"
check_abs_rel "$out/dpsnet/depth.npy" "$out/dpsnet_default/depth.npy" 1e-4 --min-depth 0 --max-depth 1e30
echo "driver_smoke: passed"
