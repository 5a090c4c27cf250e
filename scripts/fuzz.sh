#!/usr/bin/env bash
# Builds every cargo-fuzz target of fuzz/ optimised (`cargo +nightly fuzz build -O`) and runs
# each for a fixed time against a copy of its committed seed corpus, then prints per target
# the executions, executions per second, seconds and crashes. Exits non-zero when any target
# crashed (a panic, a failed oracle, a sanitizer report, a timeout or an out-of-memory).
#
#   scripts/fuzz.sh [--seconds N] [--jobs J] [--sanitizer address|none] [--summary FILE]
#                   [--keep-corpus DIR] [targets…]
#
#   --seconds N     run each target N seconds (libFuzzer -max_total_time; default 30)
#   --jobs J        fuzz J targets at a time, one libFuzzer process each (default 1; 2 on
#                   this 2-core machine halves the wall time)
#   --sanitizer S   address (default, cargo-fuzz's) or none (no ASan: several times the
#                   executions per second, for long runs; the oracles still run)
#   --summary FILE  also write the summary table, with the toolchain versions, to FILE
#   --keep-corpus D keep the grown corpora in D/<target> (default: a temporary folder,
#                   removed at the end)
#   targets         default: every target of `cargo fuzz list`; `name:S` runs that target S
#                   seconds instead of N (the long run gives slow targets more time)
#
# The committed corpus (fuzz/corpus/<target>) is only read: the run starts from a copy, so
# CI leaves the tree clean. Crash inputs land in fuzz/artifacts/<target>/ (ignored by git);
# reproduce one with `fuzz/target/x86_64-unknown-linux-gnu/release/<target> <file>` (with
# --sanitizer none: fuzz/target/sanitizer-none/…) or `cargo +nightly fuzz run -O <target>
# <file>` in fuzz/. The build honours CARGO_BUILD_JOBS.
set -euo pipefail
orig=$PWD
cd "$(dirname "$0")/../fuzz"
abs() { case $1 in /*) echo "$1" ;; *) echo "$orig/$1" ;; esac; }

seconds=30
jobs=1
sanitizer=address
summary=""
keep=""
targets=()
while [ $# -gt 0 ]; do
  case $1 in
    --seconds) seconds=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --sanitizer) sanitizer=$2; shift 2 ;;
    --summary) summary=$(abs "$2"); shift 2 ;;
    --keep-corpus) keep=$(abs "$2"); shift 2 ;;
    -h|--help) sed -n '2,24p' "$0"; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done
case $sanitizer in address|none) ;; *) echo "fuzz.sh: --sanitizer address|none" >&2; exit 2 ;; esac

if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo +nightly fuzz list)
fi
specs=("${targets[@]}")
targets=("${targets[@]%%:*}")

build_start=$(date +%s)
echo "== building ${#targets[@]} targets (cargo +nightly fuzz build -O -s $sanitizer) =="
# Each sanitizer in its own target folder: switching would otherwise rebuild everything.
target_dir=target
[ "$sanitizer" = none ] && target_dir=target/sanitizer-none
cargo +nightly fuzz build -O -s "$sanitizer" --target-dir "$target_dir"
echo "build: $(( $(date +%s) - build_start )) s"

triple=$(rustc +nightly -vV | sed -n 's/^host: //p')
bin_dir=$target_dir/$triple/release
work=$(mktemp -d "${TMPDIR:-/tmp}/vf-fuzz.XXXXXX")
trap 'rm -rf "$work"' EXIT

# One target: its corpus copy, its log, its result line in $work/result/<target>.
run_one() {
  local t=$1 secs=$2 exe=$bin_dir/$1 corpus before after start elapsed rc=0 execs crashes rate log
  corpus=${keep:+$keep/$t}
  corpus=${corpus:-$work/corpus/$t}
  log=$work/logs/$t.log
  mkdir -p "$corpus" "artifacts/$t"
  if [ -d "corpus/$t" ]; then cp -n corpus/"$t"/* "$corpus"/ 2>/dev/null || true; fi
  before=$(find "artifacts/$t" -maxdepth 1 -type f | wc -l)
  start=$(date +%s.%N)
  # -timeout: an input that takes 10 s is a hang (libFuzzer's default is 20 minutes).
  "$exe" -max_total_time="$secs" -timeout=10 -print_final_stats=1 \
    -artifact_prefix="$PWD/artifacts/$t/" "$corpus" > "$log" 2>&1 || rc=$?
  elapsed=$(echo "$(date +%s.%N) - $start" | bc)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  execs=${execs:-0}
  after=$(find "artifacts/$t" -maxdepth 1 -type f | wc -l)
  crashes=$(( after - before ))
  if [ "$rc" -ne 0 ] && [ "$crashes" -eq 0 ]; then
    crashes=1 # a failure that left no artifact (the harness itself, a signal)
  fi
  rate=$(echo "scale=0; $execs / $elapsed" | bc)
  {
    echo "-- $t: exit $rc, $(grep -E '^#[0-9]+' "$log" | tail -1)"
    if [ "$crashes" -gt 0 ]; then
      echo "!! $t: $crashes new artifact(s) in fuzz/artifacts/$t:"
      grep -m3 -E "panicked at|ERROR: (libFuzzer|AddressSanitizer)|SUMMARY" "$log" | sed 's/^/   /' || true
      find "artifacts/$t" -maxdepth 1 -type f -newermt "@${start%.*}" | sed 's/^/   /'
      tail -n 25 "$log" | sed 's/^/   | /'
    fi
  } > "$work/result/$t.txt"
  printf '%-20s %14s %10s %8.1f %8s\n' "$t" "$execs" "$rate" "$elapsed" "$crashes" \
    > "$work/result/$t.row"
}

mkdir -p "$work/logs" "$work/result"
echo
echo "== fuzzing ${#targets[@]} targets, $jobs at a time =="
running=0
for spec in "${specs[@]}"; do
  t=${spec%%:*}
  secs=$seconds
  [ "$spec" != "$t" ] && secs=${spec#*:}
  [ -x "$bin_dir/$t" ] || { echo "fuzz.sh: no binary $bin_dir/$t" >&2; exit 2; }
  if [ "$running" -ge "$jobs" ]; then
    wait -n
    running=$((running - 1))
  fi
  echo "   $t ($secs s)"
  run_one "$t" "$secs" &
  running=$((running + 1))
done
wait

rows=()
total_execs=0
total_crashes=0
for t in "${targets[@]}"; do
  cat "$work/result/$t.txt"
  row=$(cat "$work/result/$t.row")
  rows+=("$row")
  total_execs=$(( total_execs + $(echo "$row" | awk '{print $2}') ))
  total_crashes=$(( total_crashes + $(echo "$row" | awk '{print $5}') ))
done

table() {
  printf '%-20s %14s %10s %8s %8s\n' target executions exec/s seconds crashes
  printf '%s\n' "${rows[@]}"
  printf '%-20s %14s %10s %8s %8s\n' total "$total_execs" "" "" "$total_crashes"
}
echo
echo "== summary (sanitizer: $sanitizer, $jobs target(s) at a time) =="
table
if [ -n "$summary" ]; then
  {
    echo "# scripts/fuzz.sh --seconds $seconds --jobs $jobs --sanitizer $sanitizer ${specs[*]}"
    echo "# $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores, commit $(git rev-parse --short HEAD)"
    echo "# $(rustc +nightly --version); $(cargo +nightly fuzz --version)"
    echo "# build profile: release + debug assertions + overflow checks (fuzz/Cargo.toml)"
    table
  } > "$summary"
  echo "summary written to $summary"
fi
[ "$total_crashes" -eq 0 ]
