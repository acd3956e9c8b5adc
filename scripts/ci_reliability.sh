#!/usr/bin/env bash
# Reliability checks that .ci/run runs after the normal test suite:
#  0. the driver matrix's slow-compile tests (Mesa 25 at 512 bits, tests/CMakeLists.txt);
#  1. the whole project built with ASan + UBSan (build-asan/, Release + -g1)
#     and its test suite run: the host-only tests with LeakSanitizer, the rest
#     with the Khronos synchronization validation on (VKDPS_SYNC_VALIDATION=1);
#     any sanitizer report or validation message fails a test;
#  2. every fuzz target for 60 s (scripts/fuzz.sh), regressions replayed first;
#  3. install_consumer (left out of step 1) with synchronization validation,
#     and the command line's main paths under valgrind (scripts/leak_check.sh),
#     both on the normal build in build/ (built here if scripts/test.sh has not);
#  4. the Python package installed with pip, offline, into a fresh virtual
#     environment (tests/pip_install.sh).
# Each step prints its time; see docs/reliability.md for the figures measured.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh --test

step_start=$SECONDS
step_done() {
  echo "ci_reliability: $1 done in $((SECONDS - step_start)) s"
  step_start=$SECONDS
}

# The driver matrix's tests that scripts/test.sh leaves out (Mesa 25 at 512 bits: LLVM's
# compiles there take minutes), on the normal build.
[ -x build/vkdps ] || bash scripts/build.sh
ctest --test-dir build --output-on-failure -j "$(nproc)" -L slow-compile
step_done "driver matrix, Mesa 25 at 512 bits"

# Release: the CPU references in the tests are far too slow unoptimised.
# Without the Python module: an instrumented extension cannot load into the
# uninstrumented python3 (the ASan runtime must come first in the process).
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=Release -DVKDPS_SANITIZE=address,undefined -DVKDPS_BUILD_PYTHON=OFF >/dev/null
cmake --build build-asan -j "$(nproc)"
step_done "sanitizer build"

# ASan stricter about static initialisation order and use of stack memory
# after return; UBSan with stacks.
asan_options=check_initialization_order=1:strict_init_order=1:detect_stack_use_after_return=1
export UBSAN_OPTIONS=print_stacktrace=1
# LeakSanitizer runs on the tests that need no Vulkan device (host code: scene,
# image, depth, .npy and weights readers and writers, the fuzz regressions,
# input validation, the checkpoint reader and converter, the weights reader
# with each of its allocations failing in turn). In a process that
# compiles pipelines on lavapipe, LLVM 15 inside Mesa leaves 7-11 KB in 19-31
# blocks that it never frees (indirect leaks only, allocated by libLLVM, whose
# stacks read "<unknown module>" once the loader has unloaded lavapipe at
# vkDestroyInstance), so those tests run with detect_leaks=0; leaks on the
# device paths are checked by valgrind on the CLI below (leak_check.sh) and
# undestroyed Vulkan objects by the validation layer.
host_only='^((Scene|Image|DepthIo|Metrics|AtomicFile|WeightsFile|WeightsFileParse|DpsnetSchema|Npy|ConvertCheckpoint|Unpickler|TorchCheckpoint|WeightsLoad|HalfFloat|FuzzRegressions|DpsnetInputTest|ParityMeasureTest)\.|HostAllocation\.WeightsLoad$)'
ASAN_OPTIONS=$asan_options:detect_leaks=1 \
  ctest --test-dir build-asan --output-on-failure -j "$(nproc)" -R "$host_only"
step_done "sanitizer test suite, host-only tests with LeakSanitizer"
# Every other test, with synchronization validation too: VKDPS_SYNC_VALIDATION=1
# adds it to every context the tests, the CLI and the benchmark make with
# validation on. Left out: install_consumer, whose consumer projects link the
# installed, instrumented library without the sanitizer runtimes, which cannot
# work; it runs with synchronization validation on the normal build below. And Mesa 25 at 512
# bits, run on the normal build above.
VKDPS_SYNC_VALIDATION=1 ASAN_OPTIONS=$asan_options:detect_leaks=0 \
  ctest --test-dir build-asan --output-on-failure -j "$(nproc)" -LE slow-compile -E "$host_only|^install_consumer\$"
step_done "sanitizer test suite"

bash scripts/fuzz.sh 60
step_done "fuzzing"

[ -x build/vkdps ] || bash scripts/build.sh
VKDPS_SYNC_VALIDATION=1 ctest --test-dir build --output-on-failure -R '^install_consumer$'
step_done "install_consumer with synchronization validation"

bash scripts/leak_check.sh build
step_done "leak check"

bash tests/pip_install.sh
step_done "pip install"
echo "ci_reliability: all passed in $SECONDS s"
