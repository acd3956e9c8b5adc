#!/usr/bin/env bash
# `python3 -m pip install --no-build-isolation --no-index .` from a clean copy
# of the checkout into a fresh virtual environment (with Debian's numpy through
# --system-site-packages), offline, then imports the module and runs it once.
set -euo pipefail
source_dir=$(cd "${1:-$(dirname "$0")/..}" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/src" && (cd "$source_dir" && git ls-files -z --cached --others --exclude-standard | xargs -0 cp --parents -t "$work/src")
/usr/bin/python3 -m venv --system-site-packages "$work/venv"
"$work/venv/bin/python" -m pip install --quiet --no-build-isolation --no-index "$work/src"
cd "$work"  # not the checkout, whose python/ folder is not the installed package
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
print("pip_install: vkdps", vkdps.devices()[0].name, "from", vkdps.__file__)
PY
