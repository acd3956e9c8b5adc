#!/usr/bin/env bash
# Times a whole scene done today's way, one `vkdps run --method classic` per
# view with the previous and next view as sources, against one
# `vkdps reconstruct --method classic`, on the same machine back to back, and
# evaluates the reconstruction (`vkdps eval-scene`).
#
#   bash bench/compare_scene.sh SCENE WORKDIR [extra reconstruct options]
#
# SCENE is a COLMAP text model whose images.txt lists the views in capture order.
set -euo pipefail
scene=$1 work=$2
shift 2
vkdps=${VKDPS:-$(dirname "$0")/../build/vkdps}
mkdir -p "$work"
mapfile -t names < <(awk '!/^#/ && NF == 10 { print $10 }' "$scene/sparse/images.txt")
n=${#names[@]}

# Wall time and CPU time (user + sys, children included): on a machine shared
# with other work the wall time swings with the load, the CPU time much less.
TIMEFORMAT='%R %U %S'
separate=$( { time {
  for ((i = 0; i < n; ++i)); do
    sources=()
    ((i > 0)) && sources+=(--src "${names[i - 1]}")
    ((i + 1 < n)) && sources+=(--src "${names[i + 1]}")
    "$vkdps" run "$scene" -o "$work/runs/$i" --method classic --ref "${names[i]}" "${sources[@]}" --quiet 2> /dev/null
  done
}; } 2>&1)

rm -rf "$work/reconstruct"
together=$( { time "$vkdps" reconstruct "$scene" -o "$work/reconstruct" --method classic --quiet "$@" > /dev/null 2>&1; } 2>&1)

read -r s_wall s_user s_sys <<< "$separate"
read -r t_wall t_user t_sys <<< "$together"
printf '%d separate vkdps run: %.1f s wall, %.1f s CPU\n' "$n" "$s_wall" "$(echo "$s_user + $s_sys" | bc)"
printf 'one vkdps reconstruct:  %.1f s wall (%.2fx), %.1f s CPU (%.2fx)\n' "$t_wall" "$(echo "$t_wall / $s_wall" | bc -l)" \
  "$(echo "$t_user + $t_sys" | bc)" "$(echo "($t_user + $t_sys) / ($s_user + $s_sys)" | bc -l)"
"$vkdps" eval-scene "$work/reconstruct" "$scene"
