#!/usr/bin/env bash
# Checks the build's layers (CMakeLists.txt, vkdps_layer): each layer's include
# folder (BUILD/layers/NAME) links exactly the folders of src/ that
# docs/architecture.md's layer table says it sees, and an include of any other
# folder, or of the public API header where the table does not grant it, fails
# to compile there.
#   tests/layer_includes.sh BUILD_DIR SOURCE_DIR CXX
set -euo pipefail
build=$1 source=$2 cxx=$3
layers=$build/layers
table=$source/docs/architecture.md
status=0
fail() {
  echo "layer_includes: $*" >&2
  status=1
}
# The table's rows: | `vkdps_NAME` | folder folder ... | public headers |
rows=$(grep -E '^\| `vkdps_[a-z_]+` \|' "$table" || true)
[ -n "$rows" ] || {
  echo "layer_includes: no layer table in $table" >&2
  exit 1
}
seen=0
while IFS='|' read -r _ name folders headers _; do
  name=$(echo "$name" | tr -d ' `')
  want_folders=$(echo "$folders" | tr -s ' ' '\n' | grep -v '^$' | sort | tr '\n' ' ')
  want_headers=$(echo "$headers" | tr -s ' ,' '\n' | tr -d '`' | grep -v '^$' | sort | tr '\n' ' ')
  view=$layers/$name
  [ -d "$view" ] || {
    fail "$name is in $table but the build made no $view"
    continue
  }
  seen=$((seen + 1))
  got_folders=$(find "$view" -mindepth 1 -maxdepth 1 -type l -printf '%f\n' | sort | tr '\n' ' ')
  got_headers=$(find "$view/vkdps" -mindepth 1 -maxdepth 1 -type l -printf '%f\n' | sort | tr '\n' ' ')
  [ "$got_folders" = "$want_folders" ] || fail "$name sees src/ folders '$got_folders', the table says '$want_folders'"
  [ "$got_headers" = "$want_headers" ] || fail "$name sees public headers '$got_headers', the table says '$want_headers'"
  # An include of each folder and header it does not see must fail to compile there.
  for folder in "$source"/src/*/; do
    folder=$(basename "$folder")
    [ -e "$view/$folder" ] && continue
    header=$(find "$source/src/$folder" -maxdepth 1 -name '*.hpp' -printf '%f\n' | sort | head -1)
    [ -n "$header" ] || continue
    if echo "#include \"$folder/$header\"" | "$cxx" -fsyntax-only -I "$view" -x c++ - 2>/dev/null; then
      fail "$name compiles an include of $folder/$header, a folder it does not see"
    fi
  done
  if [ ! -e "$view/vkdps/vkdps.hpp" ] &&
    echo '#include "vkdps/vkdps.hpp"' | "$cxx" -fsyntax-only -I "$view" -x c++ - 2>/dev/null; then
    fail "$name compiles an include of vkdps/vkdps.hpp, which it does not see"
  fi
done <<<"$rows"
total=$(find "$layers" -mindepth 1 -maxdepth 1 -type d | wc -l)
[ "$seen" -eq "$total" ] || fail "the build made $total layer folders, the table in $table names $seen"
[ $status -eq 0 ] && echo "layer_includes: $seen layers as docs/architecture.md draws them"
exit $status
