#!/bin/bash
# One array task per shard of a scene (docs/scale-out.md):
#   sbatch --array=1-N [--gres=gpu:1] scripts/slurm/reconstruct.sbatch SCENE OUT [reconstruct options]
# Task I of N reconstructs the views I, I+N, ... into OUT, a folder every node sees;
# a task run again skips the views it finished.
#SBATCH --job-name=vkdps-shards
#SBATCH --cpus-per-task=4
#SBATCH --time=02:00:00
set -euo pipefail
if [ $# -lt 2 ] || [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  echo "usage: sbatch --array=1-N $0 SCENE OUT [vkdps reconstruct options]" >&2
  exit 2
fi
scene=$1 out=$2
shift 2
exec vkdps reconstruct "$scene" -o "$out" --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" --quiet "$@"
