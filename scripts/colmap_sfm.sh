#!/usr/bin/env bash
# Photos to a COLMAP text model that vkdps reads, with COLMAP's CPU
# structure from motion (Debian's colmap 3.8).
#
#   scripts/colmap_sfm.sh IMAGES OUT
#
# IMAGES: a folder of photos from one camera (a hand-held sequence, say).
# OUT (created, must not exist): OUT/sfm (COLMAP's database and sparse model),
# and the scene for vkdps: OUT/scene/images (undistorted) and
# OUT/scene/sparse/{cameras,images,points3D}.txt (PINHOLE cameras). Then:
#
#   vkdps reconstruct OUT/scene -o OUT/vkdps --method classic   (or --weights W)
#
# The model's scale is arbitrary; vkdps takes its sweep from the sparse points
# (README, "Scenes"), so no option is needed.
#
# The matching and mapper settings are not COLMAP's defaults: with those, the
# mapper registered 18 of the 60 images of a hand-held HoloLens sequence
# (small baselines between neighbours; issue 24), and with the mapper settings
# of that issue but default matching it split the sequence into three models
# (31, 23 and 27 images); these registered 60 of 60 in one model
# (bench/photos_to_depth.py measures it).
set -euo pipefail

if [ $# -ne 2 ]; then
  echo "usage: $0 IMAGES OUT" >&2
  exit 2
fi
images=$(realpath "$1")
out=$2
if [ ! -d "$images" ]; then
  echo "$0: $images: not a folder of images" >&2
  exit 2
fi
if [ -e "$out" ]; then
  echo "$0: $out exists; give a new folder" >&2
  exit 2
fi
command -v colmap >/dev/null || {
  echo "$0: colmap is not installed (apt-get install colmap)" >&2
  exit 2
}
mkdir -p "$out/sfm/sparse" "$out/scene"
out=$(realpath "$out")
log=$out/sfm/colmap.log
step() {
  echo "colmap_sfm: $1" >&2
  shift
  if ! colmap "$@" >>"$log" 2>&1; then
    tail -n 30 "$log" >&2
    echo "colmap_sfm: colmap $1 failed (full log: $log)" >&2
    exit 1
  fi
}

export QT_QPA_PLATFORM=offscreen # colmap 3.8 starts Qt even without a GUI
threads=$(nproc)
step "features (SIFT, CPU, 4000 per image)" feature_extractor --database_path "$out/sfm/database.db" \
  --image_path "$images" --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL \
  --SiftExtraction.use_gpu 0 --SiftExtraction.max_num_features 4000 --SiftExtraction.num_threads "$threads"
step "matching (sequential, 20 neighbours and quadratic, guided)" sequential_matcher \
  --database_path "$out/sfm/database.db" --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$threads" \
  --SequentialMatching.overlap 20 --SequentialMatching.quadratic_overlap 1 --SiftMatching.guided_matching 1
step "mapping" mapper --database_path "$out/sfm/database.db" --image_path "$images" \
  --output_path "$out/sfm/sparse" --Mapper.num_threads "$threads" \
  --Mapper.init_min_tri_angle 4 --Mapper.init_min_num_inliers 50 --Mapper.min_num_matches 10 \
  --Mapper.abs_pose_min_num_inliers 10 --Mapper.abs_pose_min_inlier_ratio 0.1 \
  --Mapper.filter_min_tri_angle 1 --Mapper.tri_min_angle 1
# The mapper may make several models; the first (0) is the largest.
[ -d "$out/sfm/sparse/0" ] || {
  echo "colmap_sfm: the mapper registered no model (log: $log)" >&2
  exit 1
}
step "undistorting to PINHOLE" image_undistorter --image_path "$images" --input_path "$out/sfm/sparse/0" \
  --output_path "$out/sfm/undistorted" --output_type COLMAP
mv "$out/sfm/undistorted/images" "$out/scene/images"
mkdir -p "$out/scene/sparse"
step "writing the text model" model_converter --input_path "$out/sfm/undistorted/sparse" \
  --output_path "$out/scene/sparse" --output_type TXT
# Two lines an image (the second, its 2D points, may be empty): the first of each pair.
registered=$(grep -v '^#' "$out/scene/sparse/images.txt" | awk 'NR % 2 == 1' | wc -l)
echo "colmap_sfm: $registered of $(find "$images" -maxdepth 1 -type f | wc -l) images registered; scene in $out/scene" >&2
