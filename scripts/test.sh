#!/usr/bin/env bash
# Installs dependencies, builds, and runs the whole test suite on lavapipe with
# the Khronos validation layer on, a test per core at once (as the sanitizer
# suite runs: the whole suite on an empty Mesa shader cache then stays within
# the README's 15 minutes). Extra arguments go to ctest (e.g. -R conv).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh --test
bash scripts/build.sh
ctest --test-dir build --no-tests=error --output-on-failure -j "$(nproc)" "$@"
