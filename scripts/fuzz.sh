#!/usr/bin/env bash
# Fuzzes the readers of hostile files with libFuzzer (fuzz/, clang, ASan + UBSan).
#
#   scripts/fuzz.sh [SECONDS]     default 60 seconds per target
#
# Builds fuzz/ into build-fuzz/, then for every fuzz/fuzz_*.cpp target:
#  1. replays each input under fuzz/regressions/<target>/ (once-found crashes
#     that must stay fixed);
#  2. fuzzes for SECONDS on a fresh copy of the seed corpus fuzz/corpus/<target>/
#     (-timeout=10 s per input, -rss_limit_mb=2048; 512 for the checkpoint
#     target, whose unpickler must keep within its byte budget).
# Targets run one per CPU core at a time, so the wall time is about
# SECONDS x targets / cores. Exits non-zero if any target finds a crash,
# uncaught exception, sanitizer report, leak, timeout or out-of-memory;
# libFuzzer saves the input at fault as
# build-fuzz/findings/<target>/{crash,leak,timeout,oom}-<sha1>: fix the bug,
# then add that file to fuzz/regressions/<target>/.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}

cmake -S fuzz -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ >/dev/null
cmake --build build-fuzz -j "$(nproc)" >/dev/null

work=build-fuzz/work
rm -rf "$work" build-fuzz/findings
mkdir -p "$work"
# The targets write every input to files; tmpfs makes that several times
# faster than a disk.
scratch_root=$PWD/$work
[ -w /dev/shm ] && scratch_root=/dev/shm
scratch=$(mktemp -d "$scratch_root/vkdps_fuzz.XXXXXX")
trap 'rm -rf "$scratch"' EXIT
export TMPDIR=$scratch
export UBSAN_OPTIONS=print_stacktrace=1:${UBSAN_OPTIONS:-}
fuzz_options=(-timeout=10)
# The unpickler charges everything it materialises against 64 MiB plus 448
# bytes a pickle byte, so a checkpoint input that needs more than this (with
# ASan's own overhead) is a budget that leaks.
rss_limit() { if [ "$1" = fuzz_torch_checkpoint ]; then echo 512; else echo 2048; fi; }

# Runs one libFuzzer command with its chatty log in a file; on failure shows
# the end of the log, which holds the report.
run_logged() {
  local log=$1
  shift
  if ! "$@" >"$log" 2>&1; then
    tail -n 80 "$log" >&2
    echo "fuzz: FAILED: $* (full log: $log)" >&2
    return 1
  fi
}

fuzz_target() {
  local target=$1
  local binary=build-fuzz/$target findings=build-fuzz/findings/$target
  mkdir -p "$findings" "$work/$target"

  local regressions=(fuzz/regressions/"$target"/*)
  if [ -e "${regressions[0]}" ]; then
    run_logged "$work/$target/regressions.log" \
      "$binary" "${fuzz_options[@]}" -rss_limit_mb="$(rss_limit "$target")" -artifact_prefix="$findings/" \
      "${regressions[@]}" || return 1
    echo "fuzz: $target: ${#regressions[@]} regression input(s) rejected cleanly"
  fi

  local corpus=$work/$target/corpus
  cp -r "fuzz/corpus/$target" "$corpus"
  run_logged "$work/$target/fuzz.log" \
    "$binary" "${fuzz_options[@]}" -rss_limit_mb="$(rss_limit "$target")" -max_total_time="$seconds" \
    -print_final_stats=1 \
    -artifact_prefix="$findings/" "$corpus" || return 1
  local runs
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/$target/fuzz.log")
  echo "fuzz: $target: $runs inputs in $seconds s, no findings; corpus grew to $(ls "$corpus" | wc -l) inputs"
}

targets=()
for source in fuzz/fuzz_*.cpp; do targets+=("$(basename "$source" .cpp)"); done
# One lane per core, each working through every lanes-th target.
lanes=$(nproc)
pids=()
for ((lane = 0; lane < lanes && lane < ${#targets[@]}; ++lane)); do
  (
    for ((i = lane; i < ${#targets[@]}; i += lanes)); do fuzz_target "${targets[i]}" || exit 1; done
  ) &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
exit "$status"
