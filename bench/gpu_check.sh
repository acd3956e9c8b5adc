#!/usr/bin/env bash
# The prepared GPU check (issues 22 and 40): in one call on a bare NVIDIA machine, the op,
# network and kernel-table tests on the NVIDIA Vulkan driver, the tuning pass (vkdps tune),
# vkdps-bench's op cases and end-to-end forwards at 320x240
# and 640x480, the official DPSNet code on PyTorch CUDA on the same checkpoint and inputs (its
# depth checked against vkdps's), and `vkdps run` on a sample scene against lavapipe's depth,
# all into one JSON.
#
#   bash bench/gpu_check.sh [--bundle DIR] [--out DIR] [--local] [--budget SECONDS]
#                           [--checkpoint FILE] [--only STEP,...] [--keep]
#
# DIR (default .gpucheck) is what bench/gpu_check_prepare.sh made on the development machine:
# the binaries, the shared libraries a bare machine may lack, the Vulkan loader's .deb, the
# validation layer, a checkpoint and the official code. The results go to --out (default
# $OUT, else gpu_check_out/): gpu_check.json (every figure, the device strings, each step's
# status), gpu_check_summary.txt and gpu_check_logs.tar.gz (each step's log).
#
# Each step has a timeout and the whole run a budget (default 420 s; steps that no longer fit
# are skipped and say so). A failing step is recorded and the script goes on: it exits 0
# whenever it could write the JSON, and the JSON says what passed.
#
# --local tests the script itself on a development machine: no loader unpacking, lavapipe
# instead of the NVIDIA driver, PyTorch on the CPU, 320x240 only and fewer runs.
# --only runs only the steps named (or named by a prefix: test, e2e, run) besides setup and
# the device strings, e.g. to rerun what failed; the others are recorded as not selected.
# --checkpoint replaces the bundle's checkpoint (vkdps and the official code read it).
# --keep keeps the work folder in /tmp (its logs are in gpu_check_logs.tar.gz either way).
#
# Deliberately no `set -e`: every step must run even when an earlier one failed.
# The functions below run through `step` (bash -c), which shellcheck cannot follow.
# shellcheck disable=SC2317
set -uo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bundle=$root/.gpucheck
out=${OUT:-$root/gpu_check_out}
local_mode=0
budget=420
checkpoint=''
only=''
keep=0
while [ $# -gt 0 ]; do
  case $1 in
    --bundle) bundle=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --local) local_mode=1; shift ;;
    --budget) budget=$2; shift 2 ;;
    --checkpoint) checkpoint=$2; shift 2 ;;
    --only) only=$2; shift 2 ;;
    --keep) keep=1; shift ;;
    -h | --help) sed -n '2,29p' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "gpu_check: unknown argument $1" >&2; exit 2 ;;
  esac
done
bundle=$(cd "$bundle" 2>/dev/null && pwd) || { echo "gpu_check: no bundle folder (run bench/gpu_check_prepare.sh)" >&2; exit 2; }
[ -f "$bundle/payload.tar.xz" ] || { echo "gpu_check: $bundle has no payload.tar.xz (run bench/gpu_check_prepare.sh)" >&2; exit 2; }
[ -n "$checkpoint" ] || checkpoint=$bundle/checkpoint.pth.tar
mkdir -p "$out"
out=$(cd "$out" && pwd)
start=$(date +%s)
deadline=$((start + budget))

work=$(mktemp -d /tmp/vkdps-gpucheck.XXXXXX)
logs=$work/logs
mkdir -p "$logs"
steps=$work/steps.tsv
: >"$steps"
echo "gpu_check: work folder $work, results to $out, budget ${budget}s" >&2

# step NAME TIMEOUT_S COMMAND...: runs the command (a program or a function of this script,
# exported) with a timeout cut to what is left of the budget, keeping 20 s for the report; its
# output goes to logs/NAME.log; records name, status (pass, fail, timeout, skipped), exit
# code, seconds and the timeout given.
step() {
  local name=$1 limit=$2
  shift 2
  local now left rc status t0 t1
  if [ -n "$only" ] && ! selected "$name"; then
    printf '%s\tskipped\t\t0\t0\tnot selected\n' "$name" >>"$steps"
    return 0
  fi
  now=$(date +%s)
  left=$((deadline - now - 20))
  [ "$limit" -gt "$left" ] && limit=$left
  if [ "$limit" -lt 10 ]; then
    printf '%s\tskipped\t\t0\t0\tout of time\n' "$name" >>"$steps"
    echo "== $name: skipped (out of time)" >&2
    return 0
  fi
  echo "== $name (timeout ${limit}s)" >&2
  t0=$(date +%s.%N)
  timeout --kill-after=10 "$limit" bash -c '"$@"' "$name" "$@" >"$logs/$name.log" 2>&1
  rc=$?
  t1=$(date +%s.%N)
  case $rc in
    0) status=pass ;;
    124 | 137) status=timeout ;;
    *) status=fail ;;
  esac
  local seconds
  seconds=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f", b - a }')
  printf '%s\t%s\t%s\t%s\t%s\t\n' "$name" "$status" "$rc" "$seconds" "$limit" >>"$steps"
  echo "   $status (rc $rc, ${seconds}s)" >&2
  tail -n 3 "$logs/$name.log" | sed 's/^/   | /' >&2
  return 0
}

# Whether --only names this step (setup and the device strings always run).
selected() {
  local want
  case $1 in setup | host | devices | devices_icd | torch) return 0 ;; esac
  for want in ${only//,/ }; do
    case $1 in "$want"*) return 0 ;; esac
  done
  return 1
}

# A Python with PyTorch: the GPU image's python3 has it (/usr/bin/python3 there does not),
# Debian's python3-torch is /usr/bin/python3.
python=''
for p in ${PYTHON:-} python3 /usr/bin/python3; do
  if command -v "$p" >/dev/null 2>&1 && "$p" -c 'import torch, numpy' >/dev/null 2>&1; then
    python=$p
    break
  fi
done
[ -n "$python" ] || python=python3

# ---------------------------------------------------------------- setup
setup() {
  set -e
  tar -C "$work" -xJf "$bundle/payload.tar.xz"
  cat "$work/payload/MANIFEST.txt"
  if [ "$local_mode" = 0 ]; then
    # The Vulkan loader, as the device tool's README says: only where the machine lacks one.
    if ldconfig -p | grep -q 'libvulkan\.so\.1'; then
      echo "loader: the machine has one: $(ldconfig -p | grep 'libvulkan\.so\.1' | head -1)"
    else
      for f in "$bundle"/*.deb; do dpkg -x "$f" /; done
      ldconfig
      echo "loader: unpacked" "$bundle"/*.deb
    fi
  fi
  # libstdc++ from the build machine only if the machine's own is older than the binaries need.
  if ! "$work/payload/bin/vkdps" --help >/dev/null 2>&1; then
    echo "the binaries do not start with the machine's libraries; adding lib-fallback (libstdc++, libgcc_s)"
    echo "$work/payload/lib-fallback" >"$work/payload/extra_lib_path"
  fi
  "$work/payload/bin/vkdps" --help >/dev/null
}
export work bundle local_mode root logs python
export -f setup
step setup 120 setup
pl=$work/payload
bin=$pl/bin
export VKDPS_GPUCHECK_EXTRA_LIBS
VKDPS_GPUCHECK_EXTRA_LIBS=$(cat "$pl/extra_lib_path" 2>/dev/null || true)
export VK_LAYER_PATH=$pl/layers

if [ "$local_mode" = 1 ]; then
  selector=llvmpipe
  export LP_NUM_THREADS=${LP_NUM_THREADS:-2}
  threads=2
  torch_devices=cpu
  configs='320x240x2'
  e2e_runs=2
  op_args=(--filter 'context1 128' --repeats 2)
  test_limit=600
  e2e_limit=600
else
  selector=NVIDIA
  threads=$(nproc)
  torch_devices=cuda,cuda-tf32
  configs='320x240x2 640x480x2'
  e2e_runs=3
  op_args=(--repeats 5)
  test_limit=150
  e2e_limit=240
fi

export pl bin selector

# ---------------------------------------------------------------- device strings
host() {
  uname -a
  grep -E '^(PRETTY_NAME|VERSION_ID)=' /etc/os-release || true
  echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(nproc) cores"
  if command -v nvidia-smi >/dev/null 2>&1; then
    nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm,clocks.max.mem,pstate --format=csv
    nvidia-smi
  else
    echo "nvidia-smi: not on this machine"
  fi
}
export -f host
step host 30 host
step devices 30 "$bin/vkdps" devices
# The NVIDIA ICD's manifest may lie outside the loader's search path (the device README).
if [ "$local_mode" = 0 ] && ! grep -qi nvidia "$logs/devices.log"; then
  for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/share/vulkan/icd.d/nvidia_icd.json \
    /etc/vulkan/icd.d/nvidia_icd.json; do
    if [ -f "$icd" ]; then
      export VK_DRIVER_FILES=$icd VK_ICD_FILENAMES=$icd
      echo "gpu_check: no NVIDIA Vulkan device by default; VK_DRIVER_FILES=$icd" >&2
      step devices_icd 30 "$bin/vkdps" devices
      break
    fi
  done
fi
step torch 60 "$python" -c '
import torch, numpy
print("torch", torch.__version__, "cuda", torch.version.cuda, "numpy", numpy.__version__)
print("cuda available", torch.cuda.is_available())
if torch.cuda.is_available():
    p = torch.cuda.get_device_properties(0)
    print("cuda device", torch.cuda.get_device_name(0), "multiprocessors", p.multi_processor_count,
          "memory MiB", p.total_memory // 2**20)
'

# ---------------------------------------------------------------- tests
# As ctest runs them (tests/CMakeLists.txt): validation layer on (carried in the bundle), and
# any validation message fails the test; the fixture counts them too.
run_test() {
  local name=$1
  VKDPS_DEVICE=$selector VKDPS_VALIDATION=1 VKDPS_SOURCE_DIR=$root \
    "$bin/$name" --gtest_output="json:$work/$name.json" --gtest_color=no
  local rc=$?
  if grep -Eq '\[validation (error|warning)\]|Validation (Error|Warning)|VUID-' "$logs/$name.log"; then
    echo "gpu_check: validation-layer messages in the output (the ctest rule fails the test)"
    return 1
  fi
  return "$rc"
}
export -f run_test
for t in test_ops test_dpsnet test_cost_filtering test_conv_tuning; do
  step "$t" "$test_limit" run_test "$t"
done

# ---------------------------------------------------------------- the tuning pass
# `vkdps tune` on the GPU: every candidate kernel of every DPSNet conv timed and checked
# against the default's output (exit 1 if one disagrees), into a cache of the work folder.
step tune 120 env VKDPS_CACHE_DIR="$work/tuning" "$bin/vkdps" tune --device "$selector" --size 320x240

# ---------------------------------------------------------------- end to end, vkdps vs the official code
# compare_torch.py writes one scene per configuration, converts the checkpoint with `vkdps
# convert`, runs vkdps-bench on it (the cold run's depth checked against the CPU reference
# network before any time), then the official code and the reference model on PyTorch on the
# same inputs, each depth checked against vkdps's (cuda-tf32: time only).
for c in $configs; do
  step "e2e_$c" "$e2e_limit" env PYTHONUNBUFFERED=1 "$python" "$root/bench/compare_torch.py" \
    --bench "$bin/vkdps-bench" --configs "$c" --runs "$e2e_runs" --device "$selector" \
    --checkpoint "$checkpoint" --official "$pl/DPSNet" --torch-devices "$torch_devices" \
    --process-runs 0 --threads "$threads" --onnxruntime /nonexistent --json "$work/e2e_$c.json"
done

# ---------------------------------------------------------------- the CLI on a real scene
# `vkdps run` on samples/mvs_test_00000 (JPEGs decoded, the .pth.tar read directly, every
# output written), against the depth lavapipe gave for the same command when the bundle was
# made: DPSNet at 320x240 (random weights, so no metrics), the classic method at its native
# 640x480 with the paper's metrics against the ground truth too.
sample_run() {
  local method=$1
  shift
  set -e
  "$bin/vkdps" run "$root/samples/mvs_test_00000" -o "$work/run_$method" --device "$selector" "$@"
  if [ "$method" = classic ]; then
    "$bin/vkdps" eval "$work/run_$method/depth.npy" "$root/samples/mvs_test_00000/0000.npy" --json \
      >"$work/run_$method.eval.json"
    cat "$work/run_$method.eval.json"
  fi
  "$python" - "$work/run_$method/depth.npy" "$pl/expected/$method.npy" <<'EOF'
import sys
import numpy as np
a, e = np.load(sys.argv[1]).astype(np.float64), np.load(sys.argv[2]).astype(np.float64)
if a.shape != e.shape:
    sys.exit('depth %s, lavapipe %s: sizes differ' % (a.shape, e.shape))
both = (a > 0) & (e > 0)
rel = np.abs(a[both] - e[both]) / e[both]
same_valid = float(((a > 0) == (e > 0)).mean())
print('against lavapipe: median relative error %.3g, max %.3g, pixels valid in both %.4f, same validity %.4f'
      % (np.median(rel), rel.max(), both.mean(), same_valid))
sys.exit(0 if np.median(rel) <= 1e-4 and same_valid >= 0.999 else 1)
EOF
}
export -f sample_run
step run_dpsnet 90 sample_run dpsnet --weights "$checkpoint" --size 320x240
step run_classic 90 sample_run classic --method classic

# ---------------------------------------------------------------- op cases
step bench_ops 150 "$bin/vkdps-bench" --no-e2e --device "$selector" --json "$work/bench_ops.json" "${op_args[@]}"

# ---------------------------------------------------------------- the report
end=$(date +%s)
tar -C "$work" -czf "$out/gpu_check_logs.tar.gz" logs
"$python" "$root/bench/gpu_check_report.py" --work "$work" --mode "$([ "$local_mode" = 1 ] && echo local || echo gpu)" \
  --selector "$selector" --wall "$((end - start))" --budget "$budget" --checkpoint "$checkpoint" \
  --json "$out/gpu_check.json" --summary "$out/gpu_check_summary.txt"
rc=$?
cat "$out/gpu_check_summary.txt" 2>/dev/null
if [ "$keep" = 1 ]; then echo "gpu_check: work folder kept: $work" >&2; else rm -rf "$work"; fi
exit $rc
