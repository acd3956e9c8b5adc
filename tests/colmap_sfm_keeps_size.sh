#!/usr/bin/env bash
# scripts/colmap_sfm.sh with COLMAP's default lens model (SIMPLE_RADIAL) keeps the
# photos' size: the undistorted scene images and the PINHOLE camera have the size of
# the photos, and the script names the camera it wrote.
#   tests/colmap_sfm_keeps_size.sh SOURCE_DIR
# Exits 77 (skipped) without Debian's colmap.
set -euo pipefail
source=$(realpath "$1")
command -v colmap >/dev/null || {
  echo "colmap_sfm_keeps_size: colmap is not installed; skipped"
  exit 77
}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp -r "$source/samples/hololens_seq_5/images" "$work/photos"
bash "$source/scripts/colmap_sfm.sh" "$work/photos" "$work/out" 2>"$work/log" || {
  cat "$work/log" >&2
  exit 1
}
grep -q "scene camera PINHOLE 540x360" "$work/log" || {
  cat "$work/log" >&2
  echo "colmap_sfm_keeps_size: the script did not report a 540x360 PINHOLE camera" >&2
  exit 1
}
/usr/bin/python3 - "$work/photos" "$work/out/scene/images" <<'PY'
import pathlib, struct, sys
def size(path):  # a PNG's IHDR
    data = path.read_bytes()[16:24]
    return struct.unpack(">II", data)
photos = {p.name: size(p) for p in pathlib.Path(sys.argv[1]).iterdir()}
scene = {p.name: size(p) for p in pathlib.Path(sys.argv[2]).iterdir()}
assert scene.keys() == photos.keys(), (sorted(scene), sorted(photos))
for name, wh in photos.items():
    assert scene[name] == wh, f"{name}: the scene image is {scene[name]}, the photo {wh}"
print(f"colmap_sfm_keeps_size: {len(scene)} images at the photos' size")
PY
