#!/usr/bin/env bash
# Installs dependencies, builds, and runs the whole test suite on lavapipe with
# the Khronos validation layer on, a test per core at once (as the sanitizer
# suite runs: the whole suite on an empty Mesa shader cache then stays within
# the README's 15 minutes), and the driver matrix (tests/CMakeLists.txt) but for
# Mesa 25 at 512 bits, which scripts/ci_reliability.sh runs. Extra arguments go
# to ctest (e.g. -R conv).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh --test
bash scripts/build.sh
# Mesa 25 at 512 bits (label slow-compile) runs in .ci/run's reliability stage instead.
ctest --test-dir build --no-tests=error --output-on-failure -j "$(nproc)" -LE slow-compile "$@"
