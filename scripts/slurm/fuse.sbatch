#!/bin/bash
# The fusion of a sharded reconstruction, on the CPU, once every shard has succeeded:
#   sbatch --dependency=afterok:SHARDS_JOB scripts/slurm/fuse.sbatch OUT [fuse options]
#SBATCH --job-name=vkdps-fuse
#SBATCH --cpus-per-task=8
#SBATCH --time=02:00:00
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: sbatch --dependency=afterok:JOB $0 OUT [vkdps fuse options]" >&2
  exit 2
fi
out=$1
shift
exec vkdps fuse "$out" --quiet "$@"
