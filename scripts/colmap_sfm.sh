#!/usr/bin/env bash
# Photos to a COLMAP text model that vkdps reads, with COLMAP's CPU
# structure from motion (Debian's colmap 3.8).
#
#   scripts/colmap_sfm.sh [--camera-model MODEL] [--camera-params P] IMAGES OUT
#
# MODEL: the camera model COLMAP fits, SIMPLE_RADIAL unless given (PINHOLE
# for photos that are undistorted already: the scene's images then keep
# their size and pixels, so depth maps line up with the photos). P: the
# camera's known intrinsics in COLMAP's order for MODEL ("fx,fy,cx,cy" for
# PINHOLE), kept fixed; give them when known, above all for a few photos
# (from 5 HoloLens frames COLMAP's own estimate of the focal length was 15-18%
# too long, and the depth accordingly poor; tests/test_cli.cpp,
# PhotosToDepthThroughColmap).
# IMAGES: a folder of photos from one camera (a hand-held sequence, say).
# OUT (created, must not exist): OUT/sfm (COLMAP's database and sparse model),
# and the scene for vkdps: OUT/scene/images (undistorted, at the photos' size)
# and OUT/scene/sparse/{cameras,images,points3D}.txt (PINHOLE cameras, printed
# at the end). Then:
#
#   vkdps reconstruct OUT/scene -o OUT/vkdps --method classic   (or --weights W)
#
# The model's scale is arbitrary; vkdps takes its sweep from the sparse points
# (README, "Scenes"), so no option is needed. For metric depth, `vkdps scale`
# finds the metres per unit from one known distance or reference camera
# centres, for `reconstruct --scale` (README, "From photos").
#
# The matching and mapper settings are not COLMAP's defaults: with those, the
# mapper registered 18 of the 60 images of a hand-held HoloLens sequence
# (small baselines between neighbours; issue 24), and with the mapper settings
# of that issue but default matching it split the sequence into three models
# (31, 23 and 27 images); these registered 60 of 60 in one model
# (bench/photos_to_depth.py measures it).
set -euo pipefail

camera_model=SIMPLE_RADIAL
camera_params=""
while [ $# -ge 2 ] && case $1 in --camera-model | --camera-params) true ;; *) false ;; esac do
  [ "$1" = --camera-model ] && camera_model=$2 || camera_params=$2
  shift 2
done
if [ $# -ne 2 ]; then
  echo "usage: $0 [--camera-model MODEL] [--camera-params P] IMAGES OUT" >&2
  exit 2
fi
# Known intrinsics: given to the reader, and not refined by bundle adjustment.
known=()
fixed=()
if [ -n "$camera_params" ]; then
  known=(--ImageReader.camera_params "$camera_params")
  fixed=(--Mapper.ba_refine_focal_length 0 --Mapper.ba_refine_principal_point 0 --Mapper.ba_refine_extra_params 0)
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
  --image_path "$images" --ImageReader.single_camera 1 --ImageReader.camera_model "$camera_model" "${known[@]}" \
  --SiftExtraction.use_gpu 0 --SiftExtraction.max_num_features 4000 --SiftExtraction.num_threads "$threads"
step "matching (sequential, 20 neighbours and quadratic, guided)" sequential_matcher \
  --database_path "$out/sfm/database.db" --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$threads" \
  --SequentialMatching.overlap 20 --SequentialMatching.quadratic_overlap 1 --SiftMatching.guided_matching 1
step "mapping" mapper --database_path "$out/sfm/database.db" --image_path "$images" \
  --output_path "$out/sfm/sparse" --Mapper.num_threads "$threads" \
  --Mapper.init_min_tri_angle 4 --Mapper.init_min_num_inliers 50 --Mapper.min_num_matches 10 \
  --Mapper.abs_pose_min_num_inliers 10 --Mapper.abs_pose_min_inlier_ratio 0.1 \
  --Mapper.filter_min_tri_angle 1 --Mapper.tri_min_angle 1 "${fixed[@]}"
# The mapper may make several models; the first (0) is the largest.
[ -d "$out/sfm/sparse/0" ] || {
  echo "colmap_sfm: the mapper registered no model (log: $log)" >&2
  exit 1
}
# The undistorted images keep the photos' size (scale 1): COLMAP's default crops
# them to the pixels with image content, a size that matches nothing the user has.
step "undistorting to PINHOLE at the photos' size" image_undistorter --image_path "$images" \
  --input_path "$out/sfm/sparse/0" --output_path "$out/sfm/undistorted" --output_type COLMAP \
  --min_scale 1 --max_scale 1
mv "$out/sfm/undistorted/images" "$out/scene/images"
mkdir -p "$out/scene/sparse"
step "writing the text model" model_converter --input_path "$out/sfm/undistorted/sparse" \
  --output_path "$out/scene/sparse" --output_type TXT
# Two lines an image (the second, its 2D points, may be empty): the first of each pair.
registered=$(grep -v '^#' "$out/scene/sparse/images.txt" | awk 'NR % 2 == 1' | wc -l)
echo "colmap_sfm: $registered of $(find "$images" -maxdepth 1 -type f | wc -l) images registered; scene in $out/scene" >&2
# The camera the depth maps are in: PINHOLE, the photos' size, COLMAP's fitted focal
# length and principal point; where the lens model was not PINHOLE, the images in
# OUT/scene/images are the photos undistorted, and the depth lines up with them.
read -r _ model width height fx fy cx cy < <(grep -v '^#' "$out/scene/sparse/cameras.txt" | head -1)
echo "colmap_sfm: scene camera $model ${width}x${height}, fx $fx fy $fy cx $cx cy $cy" >&2
if [ "$camera_model" != PINHOLE ]; then
  echo "colmap_sfm: NOTE the $camera_model lens was undistorted: depth lines up with $out/scene/images," >&2
  echo "colmap_sfm:      the photos' size with the distortion removed, not with the original photos" >&2
fi
