#!/usr/bin/env bash
# Installs the build tree into a temporary prefix and builds against it, as
# users do: tests/consumer with find_package(vkdps) (the shared library with
# OpenCV and libzip hidden from CMake, then the static one) and with
# pkg-config; the installed host-pixels example (vkdps::io, OpenCV and libzip
# hidden) on the bundled sample; and the installed Python module.
set -euo pipefail
build_dir=$1
source_dir=$2
prefix=$(mktemp -d)
trap 'rm -rf "$prefix"' EXIT
cmake --install "$build_dir" --prefix "$prefix" > /dev/null
# What a consumer of the shared library or the io component must not need.
hidden=(-DCMAKE_DISABLE_FIND_PACKAGE_OpenCV=TRUE -DCMAKE_DISABLE_FIND_PACKAGE_PkgConfig=TRUE
        -DCMAKE_DISABLE_FIND_PACKAGE_libzip=TRUE)

cmake -S "$source_dir/tests/consumer" -B "$prefix/consumer-build" -DCMAKE_PREFIX_PATH="$prefix" "${hidden[@]}" > /dev/null
cmake --build "$prefix/consumer-build" -j 2 > /dev/null
LD_LIBRARY_PATH="$prefix/lib" "$prefix/consumer-build/consumer"
cmake -S "$source_dir/tests/consumer" -B "$prefix/consumer-static" -DCMAKE_PREFIX_PATH="$prefix" -DWITH_STATIC=ON > /dev/null
cmake --build "$prefix/consumer-static" -j 2 > /dev/null
"$prefix/consumer-static/consumer_static"
PKG_CONFIG_PATH="$prefix/lib/pkgconfig" g++ -std=c++20 "$source_dir/tests/consumer/consumer.cpp" -o "$prefix/consumer-pc" \
  $(PKG_CONFIG_PATH="$prefix/lib/pkgconfig" pkg-config --cflags --libs vkdps)
# pkg-config puts the library on the rpath: no LD_LIBRARY_PATH needed.
"$prefix/consumer-pc"
# The host-pixels example through pkg-config's vkdps_io (which brings vkdps).
g++ -std=c++20 "$prefix/share/vkdps/examples/host_pixels/main.cpp" -o "$prefix/host-pixels-pc" \
  $(PKG_CONFIG_PATH="$prefix/lib/pkgconfig" pkg-config --cflags --libs vkdps_io)
"$prefix/host-pixels-pc" "$source_dir/samples/mvs_test_00000" "$prefix/depth-pc.npy"
# The embedding example, installed, builds on its own and runs with random weights.
cmake -S "$prefix/share/vkdps/examples/embed" -B "$prefix/embed-build" -DCMAKE_PREFIX_PATH="$prefix" > /dev/null
cmake --build "$prefix/embed-build" -j 2 > /dev/null
LD_LIBRARY_PATH="$prefix/lib" "$prefix/bin/vkdps" make-weights --random "$prefix/random.vkdpsw" > /dev/null
LD_LIBRARY_PATH="$prefix/lib" "$prefix/embed-build/embed" "$prefix/random.vkdpsw"
# A reconstruction folder read back through pkg-config's vkdps_io (vkdps/io/reconstruction.hpp).
LD_LIBRARY_PATH="$prefix/lib" "$prefix/bin/vkdps" reconstruct "$source_dir/samples/hololens_seq_5" -o "$prefix/recon" \
  --method classic --size 160x128 --labels 8 --quiet > /dev/null 2>&1
g++ -std=c++20 "$source_dir/tests/consumer/read_reconstruction.cpp" -o "$prefix/read-reconstruction-pc" \
  $(PKG_CONFIG_PATH="$prefix/lib/pkgconfig" pkg-config --cflags --libs vkdps_io)
"$prefix/read-reconstruction-pc" "$prefix/recon"

example=$prefix/share/vkdps/examples/host_pixels
cmake -S "$example" -B "$prefix/host-pixels-build" -DCMAKE_PREFIX_PATH="$prefix" "${hidden[@]}" > /dev/null
cmake --build "$prefix/host-pixels-build" -j 2 > /dev/null
LD_LIBRARY_PATH="$prefix/lib" "$prefix/host-pixels-build/host_pixels" "$source_dir/samples/mvs_test_00000" "$prefix/depth.npy"
/usr/bin/python3 -c "import numpy, sys; d = numpy.load(sys.argv[1]); assert d.shape == (480, 640) and (d > 0).mean() > 0.5" \
  "$prefix/depth.npy"
if LD_LIBRARY_PATH="$prefix/lib" "$prefix/host-pixels-build/host_pixels" "$prefix/no-such-scene" "$prefix/x.npy"; then
  echo "install_consumer: host_pixels accepted a missing scene" >&2
  exit 1
fi

test -x "$prefix/bin/vkdps" && test -f "$prefix/share/vkdps/FORMAT.md" && test -f "$prefix/share/vkdps/embedding.md"
# The installed Python package imports from the prefix's dist-packages.
if [ -d "$build_dir/python/vkdps" ]; then
  site=$(echo "$prefix"/lib/python3*/dist-packages)
  PYTHONPATH="$site" LD_LIBRARY_PATH="$prefix/lib" /usr/bin/python3 -c "import vkdps; print(vkdps.devices())"
fi
# The installed library is the layers the public API needs: none of the CLI's
# and tests' io, recon or CPU reference, and not OpenCV's image codecs.
if nm -DC --defined-only "$prefix/lib/libvkdps.so" | grep -E 'vkdps::(io|recon|reference)::'; then
  echo "install_consumer: libvkdps.so holds the layers above it (above)" >&2
  exit 1
fi
if ldd "$prefix/lib/libvkdps.so" | grep imgcodecs; then
  echo "install_consumer: libvkdps.so links OpenCV's image codecs" >&2
  exit 1
fi
# The io component holds the files and nothing of recon or the reference.
if nm -DC --defined-only "$prefix/lib/libvkdps_io.so" | grep -E 'vkdps::(recon|reference|net)::'; then
  echo "install_consumer: libvkdps_io.so holds more than the io layer (above)" >&2
  exit 1
fi
echo "install_consumer: find_package (shared without OpenCV and libzip, static), pkg-config (vkdps, vkdps_io, rpath), read_reconstruction, host_pixels, embed and Python passed"
