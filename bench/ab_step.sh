#!/usr/bin/env bash
# Two sim-tool builds timed against each other at the same moment: A on one CPU and B on the
# other, both running `bench-step` at once, then the CPUs swapped; prints B's time over A's for
# each run and their median. On a shared machine whose two CPUs are hardware threads of one core
# (bench/shared_caches.sh), a neighbour's load moves both builds' times together, so these
# ratios spread far less than those of runs one after the other (docs/benchmarks-history.md).
# Usage: bench/ab_step.sh A_SIM_TOOL B_SIM_TOOL [ROUNDS (6)] [STEPS (20000)] [CPU_A CPU_B (0 1)]
set -euo pipefail
a=$1 b=$2 rounds=${3:-6} steps=${4:-20000} c0=${5:-0} c1=${6:-1}
out=$(mktemp -d /tmp/ab_step.XXXXXX)
trap 'rm -rf "$out"' EXIT
us() { grep -oE '"us_per_step":[0-9.eE+-]+' "$1" | cut -d: -f2; }
ratios=()
echo "| run | A on CPU | A us/step | B us/step | B / A |"
echo "|---:|---:|---:|---:|---:|"
for r in $(seq "$rounds"); do
  for swap in 0 1; do
    if [ "$swap" = 0 ]; then ca=$c0 cb=$c1; else ca=$c1 cb=$c0; fi
    taskset -c "$ca" "$a" bench-step --steps "$steps" >"$out/a" &
    pid=$!
    taskset -c "$cb" "$b" bench-step --steps "$steps" >"$out/b"
    wait "$pid" # A's failure stops the script too
    ta=$(us "$out/a") tb=$(us "$out/b")
    ratio=$(awk -v a="$ta" -v b="$tb" 'BEGIN { printf "%.3f", b / a }')
    ratios+=("$ratio")
    printf "| %d | %s | %.2f | %.2f | %s |\n" "$(( 2 * r - 1 + swap ))" "$ca" "$ta" "$tb" "$ratio"
  done
done
printf '%s\n' "${ratios[@]}" | sort -n | awk '{ v[NR] = $1 } END {
  m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
  printf "\nB / A: median %.3f, range %.3f to %.3f over %d runs\n", m, v[1], v[NR], NR }'
