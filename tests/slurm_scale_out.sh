#!/usr/bin/env bash
# Scale-out on a real Slurm: starts a one-node cluster (munged, slurmctld, slurmd from
# Debian's slurm-wlm and munge, on the loopback, in a temporary folder), submits the
# documented array job (scripts/slurm/reconstruct.sbatch, one task per shard) on a
# sample sequence and the fusion job (scripts/slurm/fuse.sbatch) with a dependency on
# it, and checks the result is byte for byte what one unsharded run writes.
#   tests/slurm_scale_out.sh VKDPS_BINARY SOURCE_DIR
# Exits 77 (skipped) when Slurm or munge is not installed, or not as root.
set -euo pipefail
vkdps=$(realpath "$1") source=$(realpath "$2")
for tool in munged mungekey slurmctld slurmd sbatch scontrol sinfo; do
  command -v "$tool" >/dev/null || [ -x "/usr/sbin/$tool" ] || {
    echo "slurm_scale_out: $tool is not installed (Debian: slurm-wlm munge); skipped"
    exit 77
  }
done
if [ "$(id -u)" -ne 0 ]; then
  echo "slurm_scale_out: the one-node cluster runs its daemons as root; skipped"
  exit 77
fi
export PATH=/usr/sbin:$PATH
work=$(mktemp -d /tmp/vkdps-slurm.XXXXXX)
chmod 700 "$work"
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "slurm_scale_out: $*" >&2
  for log in "$work"/*.log; do
    echo "--- $log" >&2
    tail -n 20 "$log" >&2
  done
  exit 1
}
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

# munge, with its own key and socket.
mkdir -p "$work/munge"
chmod 700 "$work/munge"
mungekey --create --keyfile="$work/munge/munge.key" >/dev/null
munged --force --socket="$work/munge/socket" --key-file="$work/munge/munge.key" --log-file="$work/munged.log" \
  --pid-file="$work/munge/munged.pid" --seed-file="$work/munge/seed" --foreground &>>"$work/munged.log" &
pids+=($!)

# A one-node cluster on the loopback.
node=$(hostname -s)
mkdir -p "$work/state" "$work/spool"
cat >"$work/slurm.conf" <<CONF
ClusterName=vkdpstest
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=$(free_port)
SlurmdPort=$(free_port)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge/socket
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
MinJobAge=600
NodeName=$node NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
export SLURM_CONF=$work/slurm.conf
for _ in $(seq 50); do [ -S "$work/munge/socket" ] && break; sleep 0.1; done
slurmctld -D -i -f "$SLURM_CONF" &>>"$work/slurmctld.log" &
pids+=($!)
slurmd -D -f "$SLURM_CONF" &>>"$work/slurmd.log" &
pids+=($!)
for _ in $(seq 100); do
  state=$(sinfo -h -n "$node" -o %t 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.3
done
[ "${state:-}" = idle ] || fail "the node did not come up (state '${state:-none}')"

# The documented jobs: the shards as an array, the fusion after them.
scene=$source/samples/hololens_seq_5
options=(--method classic --size 192x144 --labels 16)
out=$work/sharded
export PATH=$(dirname "$vkdps"):$PATH
shards=$(sbatch --parsable --array=1-3 --cpus-per-task=1 --output="$work/shard-%a.log" \
  "$source/scripts/slurm/reconstruct.sbatch" "$scene" "$out" "${options[@]}")
fusion=$(sbatch --parsable --dependency="afterok:$shards" --cpus-per-task=1 --output="$work/fuse.log" \
  "$source/scripts/slurm/fuse.sbatch" "$out")
state=""
for _ in $(seq 600); do
  state=$(scontrol show job "$fusion" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -1)
  case "$state" in COMPLETED | FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY) break ;; esac
  # A failed shard leaves the fusion waiting on a dependency that can never be met.
  scontrol show job "$fusion" | grep -q 'Reason=DependencyNeverSatisfied' && fail "a shard failed, so the fusion never ran"
  sleep 0.5
done
[ "$state" = COMPLETED ] || fail "the fusion job ended $state"
for task in 1 2 3; do
  shard_state=$(scontrol show job "${shards}_$task" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -1)
  [ "$shard_state" = COMPLETED ] || fail "shard $task ended $shard_state"
done

# One unsharded run, and the two compared file by file.
"$vkdps" reconstruct "$scene" -o "$work/one" "${options[@]}" --quiet
(cd "$work/one" && find . -type f | sort) >"$work/one.files"
(cd "$out" && find . -type f | sort) >"$work/sharded.files"
diff "$work/one.files" "$work/sharded.files" >&2 || fail "the sharded run wrote other files"
count=$(wc -l <"$work/one.files")
[ "$count" -gt 15 ] || fail "only $count files written"
while read -r file; do
  cmp -s "$work/one/$file" "$out/$file" || fail "$file differs from the unsharded run's"
done <"$work/one.files"
# The jobs' own output, where ctest looks for validation messages.
cat "$work"/shard-*.log "$work/fuse.log"
echo "slurm_scale_out: 3 array tasks and the fusion after them on Slurm $(sinfo -V | cut -d' ' -f2): $count files, byte for byte the unsharded run's"
