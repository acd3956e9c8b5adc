#!/usr/bin/env bash
# Prepares what bench/gpu_check.sh needs on a bare NVIDIA machine that reaches no package
# registry, into one git-ignored folder (default .gpucheck/ in the repository root):
#
#   bash bench/gpu_check_prepare.sh [DIR]        (on the Debian 12 development machine)
#
#   DIR/payload.tar.xz     bin/ (wrappers) and libexec/ (stripped): vkdps, vkdps-bench, test_ops,
#                          test_dpsnet, test_cost_filtering, test_conv_tuning; lib/: the shared libraries they
#                          need beyond glibc and the Vulkan loader; lib-fallback/: libstdc++ and
#                          libgcc_s, used only if the machine's own are too old; layers/: the
#                          Khronos validation layer (the tests run with it, as ctest runs them);
#                          DPSNet/: what bench/official_dpsnet.py imports of the official code
#                          (from peers/DPSNet, never committed); expected/: lavapipe's depth for
#                          the sample-scene runs the check repeats; MANIFEST.txt
#   DIR/libvulkan1_*.deb   the Vulkan loader (unpacked there as the device tool's README says)
#   DIR/checkpoint.pth.tar random DPSNet weights in the official checkpoint's layout (zip
#                          format, `module.` keys): vkdps and the official code read this file
#
# Debian's OpenCV cannot travel: libopencv_imgcodecs pulls in GDAL, GDCM, OpenEXR and 137
# other libraries, 190 MB (53 MB with zstd -19), against a 64 MiB limit for everything that
# travels. So the binaries come from a second build, build-portable/, against a static OpenCV
# 4.6.0 (Debian's source package, the same version) with only core, imgproc and imgcodecs
# (PNG and JPEG through the system's libpng and libjpeg): built once, about 20-40 minutes on
# two cores, then reused. The normal build/ is not touched.
#
# Needs: the build dependencies (scripts/install_deps.sh --test), network for the OpenCV
# source and the loader's .deb (apt-get), /usr/bin/python3 with torch (Debian's
# python3-torch) for the checkpoint, peers/DPSNet (see bench/README.md), lavapipe.
# JOBS (default 2) sets the build's parallelism; everything runs under nice.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
dir=${1:-$root/.gpucheck}
jobs=${JOBS:-2}
python=${PYTHON:-/usr/bin/python3}
portable=$root/build-portable
ocv_src=$portable/opencv-src
ocv_build=$portable/opencv-build
ocv_inst=$portable/opencv
vk_build=$portable/vkdps
stage=$portable/stage
targets=(vkdps vkdps-bench test_ops test_dpsnet test_cost_filtering test_conv_tuning)
official=$root/peers/DPSNet
n() { nice -n 19 "$@"; }

for f in models/PSNet.py models/submodule.py models/__init__.py inverse_warp.py; do
  [ -f "$official/$f" ] || { echo "gpu_check_prepare: $official/$f is missing: clone the official code into peers/DPSNet (bench/README.md)" >&2; exit 2; }
done
"$python" -c 'import torch' 2>/dev/null || { echo "gpu_check_prepare: $python has no torch (apt-get install python3-torch)" >&2; exit 2; }

# ---------------------------------------------------------------- a static, lean OpenCV
if [ ! -f "$ocv_inst/lib/cmake/opencv4/OpenCVConfig.cmake" ]; then
  if [ ! -f "$ocv_src/CMakeLists.txt" ]; then
    dl=$portable/opencv-download
    mkdir -p "$dl/lists/partial" "$dl/cache/archives/partial"
    echo 'deb-src http://deb.debian.org/debian bookworm main' >"$dl/sources.list"
    o=(-oDir::Etc::SourceList="$dl/sources.list" -oDir::Etc::SourceParts=/dev/null
      -oDir::State::Lists="$dl/lists" -oDir::Cache="$dl/cache")
    apt-get "${o[@]}" update
    (cd "$dl" && apt-get "${o[@]}" source --download-only opencv)
    mkdir -p "$ocv_src"
    orig=("$dl"/opencv_*+dfsg.orig.tar.xz)
    n tar -C "$ocv_src" --strip-components=1 -xf "${orig[0]}"
  fi
  n cmake -S "$ocv_src" -B "$ocv_build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$ocv_inst" \
    -DBUILD_LIST=core,imgproc,imgcodecs -DBUILD_SHARED_LIBS=OFF -DENABLE_PIC=ON \
    -DBUILD_TESTS=OFF -DBUILD_PERF_TESTS=OFF -DBUILD_EXAMPLES=OFF -DBUILD_DOCS=OFF -DBUILD_opencv_apps=OFF \
    -DBUILD_JAVA=OFF -DBUILD_opencv_python3=OFF -DBUILD_opencv_python2=OFF \
    -DBUILD_ZLIB=OFF -DBUILD_PNG=OFF -DBUILD_JPEG=OFF -DBUILD_TIFF=OFF -DBUILD_WEBP=OFF -DBUILD_OPENJPEG=OFF \
    -DBUILD_OPENEXR=OFF -DBUILD_ITT=OFF -DBUILD_IPP_IW=OFF \
    -DWITH_PNG=ON -DWITH_JPEG=ON -DWITH_TIFF=OFF -DWITH_WEBP=OFF -DWITH_OPENJPEG=OFF -DWITH_JASPER=OFF \
    -DWITH_OPENEXR=OFF -DWITH_GDAL=OFF -DWITH_GDCM=OFF -DWITH_IMGCODEC_HDR=OFF -DWITH_IMGCODEC_SUNRASTER=OFF \
    -DWITH_IMGCODEC_PXM=OFF -DWITH_IMGCODEC_PFM=OFF -DWITH_TBB=OFF -DWITH_OPENMP=OFF -DWITH_IPP=OFF -DWITH_ITT=OFF \
    -DWITH_LAPACK=OFF -DWITH_EIGEN=OFF -DWITH_OPENCL=OFF -DWITH_VA=OFF -DWITH_VA_INTEL=OFF -DWITH_PROTOBUF=OFF \
    -DWITH_QUIRC=OFF -DWITH_ADE=OFF -DWITH_1394=OFF -DWITH_FFMPEG=OFF -DWITH_GSTREAMER=OFF -DWITH_V4L=OFF \
    -DWITH_GTK=OFF -DWITH_QT=OFF -DWITH_VTK=OFF -DWITH_CUDA=OFF -DWITH_OPENVX=OFF -DWITH_HALIDE=OFF \
    -DWITH_CAROTENE=OFF -DOPENCV_GENERATE_PKGCONFIG=OFF
  n cmake --build "$ocv_build" -j"$jobs"
  n cmake --install "$ocv_build" >/dev/null
fi

# ---------------------------------------------------------------- the binaries, against it
n cmake -S "$root" -B "$vk_build" -DCMAKE_BUILD_TYPE=Release -DOpenCV_DIR="$ocv_inst/lib/cmake/opencv4" \
  -DVKDPS_BUILD_EXAMPLES=OFF >/dev/null
n cmake --build "$vk_build" -j"$jobs" --target "${targets[@]}"

rm -rf "$stage"
pl=$stage/payload
mkdir -p "$pl"/{bin,libexec,lib,lib-fallback,layers,DPSNet/models,expected}
for t in "${targets[@]}"; do
  src=$vk_build/$t
  [ -f "$src" ] || src=$vk_build/tests/$t
  strip --strip-unneeded -o "$pl/libexec/$t" "$src"
  cat >"$pl/bin/$t" <<EOF
#!/bin/sh
# The GPU-check bundle's $t: the bundle's libraries first (bench/gpu_check_prepare.sh).
here=\$(cd "\$(dirname "\$0")/.." && pwd)
LD_LIBRARY_PATH="\$here/lib\${VKDPS_GPUCHECK_EXTRA_LIBS:+:\$VKDPS_GPUCHECK_EXTRA_LIBS}\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}"
export LD_LIBRARY_PATH
exec "\$here/libexec/$t" "\$@"
EOF
  chmod +x "$pl/bin/$t"
done

# The shared libraries, but glibc's (the machine's own is newer: Ubuntu 24.04's 2.39 on the GPU
# image) and the loader's (the .deb); libstdc++ and libgcc_s only as a fallback.
for t in "${targets[@]}"; do ldd "$pl/libexec/$t"; done | awk '/=>/ { print $1, $3 }' | sort -u |
  while read -r name path; do
    case $name in
      linux-vdso* | ld-linux* | libc.so.* | libm.so.* | libpthread.so.* | libdl.so.* | librt.so.* | libresolv.so.* | libvulkan.so.*) ;;
      libstdc++.so.* | libgcc_s.so.*) cp -L "$path" "$pl/lib-fallback/$name" ;;
      *) cp -L "$path" "$pl/lib/$name" ;;
    esac
  done
layer=/usr/lib/x86_64-linux-gnu/libVkLayer_khronos_validation.so
manifest=/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json
if [ ! -f "$layer" ] || [ ! -f "$manifest" ]; then
  echo "gpu_check_prepare: no validation layer (apt-get install vulkan-validationlayers)" >&2
  exit 2
fi
strip --strip-unneeded -o "$pl/layers/libVkLayer_khronos_validation.so" "$layer"
sed 's#"library_path": *"[^"]*"#"library_path": "./libVkLayer_khronos_validation.so"#' "$manifest" \
  >"$pl/layers/VkLayer_khronos_validation.json"
grep -q '"library_path": "./libVkLayer_khronos_validation.so"' "$pl/layers/VkLayer_khronos_validation.json"

cp "$official"/models/{__init__,PSNet,submodule}.py "$pl/DPSNet/models/"
cp "$official/inverse_warp.py" "$pl/DPSNet/"
[ -f "$official/LICENSE" ] && cp "$official/LICENSE" "$pl/DPSNet/"

# ---------------------------------------------------------------- checkpoint and loader
mkdir -p "$dir"
rm -f "$dir"/*.deb "$dir/payload.tar.xz"
"$python" - "$root" "$dir/checkpoint.pth.tar" <<'EOF'
import os
import sys
sys.path.insert(0, os.path.join(sys.argv[1], 'tests', 'reference'))
import dpsnet_torch as D  # noqa: E402
# Random weights in the official checkpoint's layout: {'state_dict', 'epoch'}, `module.` keys.
# Zip format: PyTorch >= 2.6 loads it with weights_only=True, its default.
D.save_checkpoint(D.randomize_weights(D.DPSNet(64, 0.5), seed=0), sys.argv[2], zip_format=True, module_prefix=True)
EOF
(cd "$dir" && apt-get download libvulkan1 >/dev/null)

# ---------------------------------------------------------------- lavapipe's depth for the sample runs
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
export LP_NUM_THREADS=${LP_NUM_THREADS:-2}
n "$pl/bin/vkdps" run "$root/samples/mvs_test_00000" -o "$tmp/dpsnet" --device llvmpipe --quiet \
  --weights "$dir/checkpoint.pth.tar" --size 320x240
n "$pl/bin/vkdps" run "$root/samples/mvs_test_00000" -o "$tmp/classic" --device llvmpipe --quiet --method classic
cp "$tmp/dpsnet/depth.npy" "$pl/expected/dpsnet.npy"
cp "$tmp/classic/depth.npy" "$pl/expected/classic.npy"

glibc=$(for f in "$pl"/libexec/* "$pl"/lib/*; do objdump -T "$f"; done | grep -o 'GLIBC_[0-9.]*' | sort -uV | tail -1)
cxx=$(for f in "$pl"/libexec/* "$pl"/lib/* "$pl"/layers/*.so; do objdump -T "$f"; done | grep -o 'GLIBCXX_[0-9.]*' | sort -uV | tail -1)
{
  echo "vkdps GPU-check bundle, made $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(. /etc/os-release && echo "$PRETTY_NAME")"
  echo "commit: $(git -C "$root" rev-parse HEAD)$(git -C "$root" diff --quiet HEAD -- . ':!peers' 2>/dev/null || echo ' (with uncommitted changes)')"
  echo "opencv: 4.6.0 (Debian source), static: core imgproc imgcodecs (PNG, JPEG)"
  echo "needs: $glibc, $cxx (lib-fallback has libstdc++ $(basename "$(readlink -f /usr/lib/x86_64-linux-gnu/libstdc++.so.6)"))"
  echo "loader: $(cd "$dir" && echo *.deb); validation layer: vulkan-validationlayers $(dpkg-query -W -f '${Version}' vulkan-validationlayers)"
  echo "official DPSNet: $(git -C "$official" rev-parse HEAD 2>/dev/null || echo unknown) (models/, inverse_warp.py)"
  echo "checkpoint: random weights, seed 0 (tests/reference/dpsnet_torch.py), sha256 $(sha256sum "$dir/checkpoint.pth.tar" | cut -c1-16)"
  echo "expected/: lavapipe ($(LP_NUM_THREADS=2 "$pl/bin/vkdps" devices | awk 'NR == 2 { $1 = $2 = $3 = $4 = ""; print }' | sed 's/^ *//'))"
  echo "files:"
  (cd "$stage" && find payload -type f -printf '  %10s  %p\n' | sort -k2)
} >"$pl/MANIFEST.txt"
cat "$pl/MANIFEST.txt"

n tar -C "$stage" -cf - payload | n xz -9 -T1 >"$dir/payload.tar.xz"

echo
echo "== $dir"
ls -l "$dir"
total=$(du -cb "$dir"/* | tail -1 | cut -f1)
tree=$(git -C "$root" ls-files -z --cached --others --exclude-standard | (cd "$root" && xargs -0 du -cb 2>/dev/null) | awk '$2 == "total" { s += $1 } END { print s }')
unpacked=$(du -sb "$pl" | cut -f1)
awk -v b="$total" -v u="$unpacked" -v t="$tree" 'BEGIN {
  m = 1048576
  printf "bundle %.1f MiB (payload unpacked %.1f MiB); with the working tree that travels (%.1f MiB): %.1f MiB of the 64 MiB limit\n", b / m, u / m, t / m, (b + t) / m
  if (b + t > 64 * m) { print "gpu_check_prepare: over the device tool'"'"'s 64 MiB limit" > "/dev/stderr"; exit 1 }
}'
