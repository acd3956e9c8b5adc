#!/usr/bin/env bash
# Installs dependencies, builds, estimates depth for the bundled sample scene
# with the weights-free classic method, and scores it against the scene's
# ground truth. Outputs land in out/mvs_test_00000/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh
build/vkdps run samples/mvs_test_00000 -o out/mvs_test_00000 --method classic
build/vkdps eval out/mvs_test_00000/depth.npy samples/mvs_test_00000/0000.npy
