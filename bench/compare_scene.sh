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

start=$(date +%s.%N)
for ((i = 0; i < n; ++i)); do
  sources=()
  ((i > 0)) && sources+=(--src "${names[i - 1]}")
  ((i + 1 < n)) && sources+=(--src "${names[i + 1]}")
  "$vkdps" run "$scene" -o "$work/runs/$i" --method classic --ref "${names[i]}" "${sources[@]}" --quiet
done
separate=$(echo "$(date +%s.%N) - $start" | bc)

rm -rf "$work/reconstruct"
start=$(date +%s.%N)
"$vkdps" reconstruct "$scene" -o "$work/reconstruct" --method classic --quiet "$@" > /dev/null
together=$(echo "$(date +%s.%N) - $start" | bc)

printf '%d separate vkdps run: %.1f s\none vkdps reconstruct:  %.1f s (%.2fx)\n' "$n" "$separate" "$together" \
  "$(echo "$together / $separate" | bc -l)"
"$vkdps" eval-scene "$work/reconstruct" "$scene"
