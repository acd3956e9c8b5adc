#!/usr/bin/env bash
# Installs dependencies, builds, and runs the whole test suite on lavapipe with
# the Khronos validation layer on. Extra arguments go to ctest (e.g. -R conv).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh --test
bash scripts/build.sh
ctest --test-dir build --no-tests=error --output-on-failure "$@"
