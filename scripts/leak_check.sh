#!/usr/bin/env bash
# Runs the vkdps command line's main paths under valgrind's memcheck and fails
# on any memory error or definite leak:
#   devices; run --method classic (DeMoN sample, 160x128, 8 labels); eval of
#   that run's outputs against each other (the sample's ground truth is
#   640x480), through all three depth readers and both output formats;
#   and the bad-input paths (missing scene, corrupt weights file, malformed
#   poses.txt, a code-execution checkpoint through convert and run --weights,
#   a tiny checkpoint that is not DPSNet's), which must exit 2 after
#   unwinding cleanly.
#
#   scripts/leak_check.sh [BUILD_DIR]     default build/ (scripts/build.sh)
#
# valgrind exits 1 (--error-exitcode) on an error or definite leak; the
# paths above otherwise exit 0 or 2, so any other status is a failure.
# Suppressions (scripts/valgrind.supp) cover only code outside vkdps. The
# classic run dominates the time (about 40 s; valgrind is slow).
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
vkdps=$build/vkdps
if [ ! -x "$vkdps" ]; then
  echo "leak_check: $vkdps not found; build first (scripts/build.sh)" >&2
  exit 1
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export VKDPS_DEVICE=${VKDPS_DEVICE:-llvmpipe}
failed=0

# check NAME EXPECTED_STATUS ARGS...: one vkdps command under memcheck.
check() {
  local name=$1 expected=$2
  shift 2
  local status=0
  valgrind --leak-check=full --errors-for-leak-kinds=definite --error-exitcode=1 \
    --suppressions=scripts/valgrind.supp --log-file="$work/$name.valgrind" \
    "$vkdps" "$@" >"$work/$name.out" 2>&1 || status=$?
  if [ "$status" -ne "$expected" ]; then
    cat "$work/$name.out" "$work/$name.valgrind" >&2
    echo "leak_check: FAILED: vkdps $* exited $status, expected $expected" >&2
    failed=1
  else
    echo "leak_check: $name: $(grep -o 'ERROR SUMMARY: [0-9]* errors' "$work/$name.valgrind"), exit $status"
  fi
}

sample=samples/mvs_test_00000
check devices 0 devices
check run_classic 0 run "$sample" -o "$work/out" --method classic --size 160x128 --labels 8 --quiet
check eval_npy_png 0 eval "$work/out/depth.npy" "$work/out/depth.png"
check eval_pfm_npy 0 eval "$work/out/depth.pfm" "$work/out/depth.npy" --json

check missing_scene 2 run "$work/no_such_scene" -o "$work/x" --method classic
printf 'VKDPSWT\0 not really a weights file' >"$work/corrupt.vkdpsw"
check corrupt_weights 2 run "$sample" -o "$work/x" --weights "$work/corrupt.vkdpsw"
check crafted_checkpoint 2 convert fuzz/regressions/fuzz_torch_checkpoint/code_execution_nested.zip.pth -o "$work/x.vkdpsw"
check crafted_checkpoint_run 2 run "$sample" -o "$work/x" --weights fuzz/regressions/fuzz_torch_checkpoint/code_execution_nested.legacy.pth
check tiny_checkpoint 2 convert fuzz/corpus/fuzz_torch_checkpoint/tiny_legacy.pth -o "$work/x.vkdpsw"
mkdir "$work/bad_scene"
cp "$sample"/*.jpg "$sample/cam.txt" "$work/bad_scene/"
echo "1 0 0 0 0 1 0 0 0 0 1" >"$work/bad_scene/poses.txt"
check malformed_poses 2 run "$work/bad_scene" -o "$work/x" --method classic

exit "$failed"
