#!/usr/bin/env bash
# `python3 -m pip install -v --no-build-isolation --no-index .` from a clean copy
# of the checkout into a fresh virtual environment (with Debian's numpy through
# --system-site-packages), offline, then imports the module and runs it once.
set -euo pipefail
source_dir=$(cd "${1:-$(dirname "$0")/..}" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/src" && (cd "$source_dir" && git ls-files -z --cached --others --exclude-standard | xargs -0 cp --parents -t "$work/src")
/usr/bin/python3 -m venv --system-site-packages "$work/venv"
# -v, as the README says: pip then shows the build's progress, which this checks.
if ! "$work/venv/bin/python" -m pip install -v --no-build-isolation --no-index "$work/src" >"$work/pip.log" 2>&1; then
  cat "$work/pip.log"
  exit 1
fi
for progress in "vkdps: configuring with CMake" "vkdps: building the library" "Built target vkdps_python"; do
  grep -q "$progress" "$work/pip.log" || { echo "pip_install: no \"$progress\" in pip -v's output" >&2; exit 1; }
done
cd "$work"  # not the checkout, whose python/ folder is not the installed package
# The command comes with the package, on the environment's PATH, and so does `python -m vkdps`.
"$work/venv/bin/vkdps" run "$source_dir/samples/mvs_test_00000" -o "$work/cli" --method classic --labels 16 --quiet
"$work/venv/bin/python" -m vkdps --help | grep -q "reconstruct"
"$work/venv/bin/python" - "$source_dir/samples/mvs_test_00000" <<'PY'
import sys
import vkdps

assert vkdps.__file__.startswith(sys.prefix), vkdps.__file__
scene = vkdps.load_scene(sys.argv[1])
views = scene.views[:2]
estimator = vkdps.DepthEstimator(vkdps.Context(), method="classic")
result = estimator.run([vkdps.read_image(v.image_path) for v in views], [v.K for v in views], [v.pose for v in views],
                       labels=16)
assert result.depth.shape == (480, 640) and (result.depth > 0).mean() > 0.5
import numpy as np
assert np.array_equal(result.depth, np.load("cli/depth.npy")), "the packaged command's depth is the module's"
print("pip_install: vkdps", vkdps.devices()[0].name, "from", vkdps.__file__)
PY
