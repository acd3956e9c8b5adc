#!/usr/bin/env bash
# Reliability checks that .ci/run runs after the normal test suite:
#  1. the whole project built with ASan + UBSan (build-asan/, Release + -g1)
#     and its test suite run with leak detection on and with the Khronos
#     synchronization validation on (VKDPS_SYNC_VALIDATION=1): any sanitizer
#     report or validation message fails a test;
#  2. every fuzz target for 60 s (scripts/fuzz.sh), regressions replayed first;
#  3. install_consumer (left out of step 1) with synchronization validation,
#     and the command line's main paths under valgrind (scripts/leak_check.sh),
#     both on the normal build in build/ (built here if scripts/test.sh has not).
# Each step prints its time; see docs/reliability.md for the figures measured.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh

step_start=$SECONDS
step_done() {
  echo "ci_reliability: $1 done in $((SECONDS - step_start)) s"
  step_start=$SECONDS
}

# Release: the CPU references in the tests are far too slow unoptimised.
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=Release -DVKDPS_SANITIZE=address,undefined >/dev/null
cmake --build build-asan -j "$(nproc)"
step_done "sanitizer build"

# Leak detection is on by default; the rest makes ASan stricter about static
# initialisation order and use of stack memory after return.
# verify_asan_link_order=0 allows the LD_PRELOAD below (lavapipe is not
# instrumented and needs no ASan runtime).
asan_options=detect_leaks=1:check_initialization_order=1:strict_init_order=1:detect_stack_use_after_return=1:verify_asan_link_order=0
# LeakSanitizer: LLVM inside lavapipe leaks a few KB per process (see
# scripts/lsan.supp); lavapipe stays loaded to the end so that those stacks name
# it and can be suppressed, rather than reading "<unknown module>".
lsan_options=suppressions=$PWD/scripts/lsan.supp:print_suppressions=0
lavapipe=$(sed -n 's/.*"library_path": *"\([^"]*\)".*/\1/p' /usr/share/vulkan/icd.d/lvp_icd.*.json | head -n 1)
[ -f "$lavapipe" ] || { echo "ci_reliability: lavapipe (libvulkan_lvp.so) not found" >&2; exit 1; }
# Left out here: install_consumer, whose consumer projects link the installed,
# instrumented library without the sanitizer runtimes, which cannot work; it
# runs with synchronization validation on the normal build below.
# VKDPS_SYNC_VALIDATION=1 adds synchronization validation to every context the
# tests, the CLI and the benchmark make with validation on.
VKDPS_SYNC_VALIDATION=1 ASAN_OPTIONS=$asan_options LSAN_OPTIONS=$lsan_options LD_PRELOAD=$lavapipe \
  UBSAN_OPTIONS=print_stacktrace=1 ctest --test-dir build-asan --output-on-failure -j "$(nproc)" -E '^install_consumer$'
step_done "sanitizer test suite"

bash scripts/fuzz.sh 60
step_done "fuzzing"

[ -x build/vkdps ] || bash scripts/build.sh
VKDPS_SYNC_VALIDATION=1 ctest --test-dir build --output-on-failure -R '^install_consumer$'
step_done "install_consumer with synchronization validation"

bash scripts/leak_check.sh build
step_done "leak check"
echo "ci_reliability: all passed in $SECONDS s"
