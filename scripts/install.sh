#!/usr/bin/env bash
# Installs vkdps for this machine's users: the packages it needs (with the
# Python module's), a Release build, then `cmake --install` into PREFIX
# (default /usr/local): the CLI, the libraries and their CMake and pkg-config
# packages, and the Python package where Debian's python3 finds it
# (PREFIX/lib/python3.X/dist-packages).
#   scripts/install.sh [PREFIX]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "-h" ] || [ "${1:-}" = "--help" ]; then
  sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//'
  exit 0
fi
prefix=${1:-/usr/local}
bash scripts/install_deps.sh --python
bash scripts/build.sh
cmake --install build --prefix "$prefix" >/dev/null
# The shared libraries' cache, for programs linking them from a system prefix.
if [ "$(id -u)" -eq 0 ] && command -v ldconfig >/dev/null; then ldconfig; fi
echo "vkdps installed into $prefix: $prefix/bin/vkdps, python3 -c 'import vkdps'"
