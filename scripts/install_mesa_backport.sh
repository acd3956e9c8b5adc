#!/usr/bin/env bash
# Makes Mesa 25's lavapipe (Debian 12's bookworm-backports, the release Debian 13, current
# Ubuntu and Fedora ship) available beside the system's Mesa 22.3, for the test suite's driver
# matrix, without replacing anything: the backport's mesa-vulkan-drivers and the libdrm it
# needs are downloaded with apt from Debian's own archive (through a private package list, so
# the system's apt sources and installed packages stay as they are) and unpacked into
# drivers/mesa-VERSION/ of this checkout, with an ICD file naming its lavapipe.
#
#   scripts/install_mesa_backport.sh [FOLDER]    (default: drivers/ of this checkout)
#
# Then, to run anything on it:  source drivers/mesa-VERSION/env.sh
# Safe to re-run: an unpacked driver is kept.
set -euo pipefail
cd "$(dirname "$0")/.."
dest=$(realpath -m "${1:-drivers}")
suite=bookworm-backports
packages=(mesa-vulkan-drivers libdrm2 libdrm-amdgpu1)

if compgen -G "$dest/mesa-*/lvp_icd.json" >/dev/null; then
  exit 0
fi
multiarch=$(gcc -print-multiarch)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/lists/partial" "$work/archives/partial"
echo "deb http://deb.debian.org/debian $suite main" >"$work/sources.list"
apt_options=(-o "Dir::Etc::SourceList=$work/sources.list" -o Dir::Etc::SourceParts=/dev/null
  -o "Dir::State::Lists=$work/lists" -o "Dir::Cache::Archives=$work/archives"
  -o APT::Sandbox::User=root)
echo "vkdps: fetching Mesa's lavapipe from $suite into $dest" >&2
apt-get "${apt_options[@]}" update -qq
version=$(apt-cache "${apt_options[@]}" policy mesa-vulkan-drivers | sed -n 's/^ *Candidate: //p')
case "$version" in
  "" | "(none)" | 22.*)
    echo "vkdps: $suite offers no newer mesa-vulkan-drivers (candidate: ${version:-none})" >&2
    exit 1
    ;;
esac
(cd "$work" && apt-get "${apt_options[@]}" download -qq "${packages[@]/%//$suite}")
upstream=${version%%-*}
folder="$dest/mesa-$upstream"
rm -rf "$folder.partial"
mkdir -p "$folder.partial/root"
for deb in "$work"/*.deb; do dpkg-deb -x "$deb" "$folder.partial/root"; done
lib="$folder/root/usr/lib/$multiarch"
[ -f "$folder.partial/root/usr/lib/$multiarch/libvulkan_lvp.so" ] || {
  echo "vkdps: the unpacked packages hold no libvulkan_lvp.so" >&2
  exit 1
}
cat >"$folder.partial/lvp_icd.json" <<EOF
{
  "file_format_version": "1.0.0",
  "ICD": {"library_path": "$lib/libvulkan_lvp.so", "api_version": "1.3.0"}
}
EOF
# The backport's lavapipe loads its own libdrm, which is newer than Debian 12's.
cat >"$folder.partial/env.sh" <<EOF
# Runs Vulkan programs in this shell on Mesa $version's lavapipe alone.
export VK_DRIVER_FILES=$folder/lvp_icd.json VK_ICD_FILENAMES=$folder/lvp_icd.json
export LD_LIBRARY_PATH=$lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}
EOF
echo "$version" >"$folder.partial/VERSION"
mv "$folder.partial" "$folder"
echo "vkdps: Mesa $version's lavapipe is in $folder (source $folder/env.sh to use it)" >&2
