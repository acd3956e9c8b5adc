#!/usr/bin/env bash
# Installs the build tree into a temporary prefix, builds tests/consumer against
# it with find_package(vkdps) (shared and static) and with pkg-config, and runs them.
set -euo pipefail
build_dir=$1
source_dir=$2
prefix=$(mktemp -d)
trap 'rm -rf "$prefix"' EXIT
cmake --install "$build_dir" --prefix "$prefix" > /dev/null
cmake -S "$source_dir/tests/consumer" -B "$prefix/consumer-build" -DCMAKE_PREFIX_PATH="$prefix" > /dev/null
cmake --build "$prefix/consumer-build" -j 2 > /dev/null
LD_LIBRARY_PATH="$prefix/lib" "$prefix/consumer-build/consumer"
"$prefix/consumer-build/consumer_static"
PKG_CONFIG_PATH="$prefix/lib/pkgconfig" g++ -std=c++20 "$source_dir/tests/consumer/consumer.cpp" -o "$prefix/consumer-pc" \
  $(PKG_CONFIG_PATH="$prefix/lib/pkgconfig" pkg-config --cflags --libs vkdps)
LD_LIBRARY_PATH="$prefix/lib" "$prefix/consumer-pc"
test -x "$prefix/bin/vkdps" && test -f "$prefix/share/vkdps/FORMAT.md"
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
echo "install_consumer: find_package (shared, static) and pkg-config consumers passed"
