#!/usr/bin/env bash
# Two sim-tool builds timed in turn on one CPU, many short runs each: prints each build's least
# time per step, their ratio (B / A) and the median of the per-pair ratios. On a shared machine a
# neighbour only ever adds time, so the least of many short runs is the steadiest estimate of a
# build's own speed (a build against itself: within 1.5 %, docs/benchmarks-history.md);
# bench/ab_step.sh runs the two at once instead, one per CPU.
# Usage: bench/least_of_pairs.sh A_SIM_TOOL B_SIM_TOOL [PAIRS (30)] [STEPS (3000)] [CPU (1)]
set -euo pipefail
a=$1 b=$2 pairs=${3:-30} steps=${4:-3000} cpu=${5:-1}
us() { taskset -c "$cpu" "$1" bench-step --steps "$steps" | grep -oE '"us_per_step":[0-9.eE+-]+' | cut -d: -f2; }
for _ in $(seq "$pairs"); do
  echo "$(us "$a") $(us "$b")"
done | awk '{ print $1, $2, $2 / $1 }' | sort -g -k3,3 | awk '
  NR == 1 || $1 < ma { ma = $1 }
  NR == 1 || $2 < mb { mb = $2 }
  { r[NR] = $3 }
  END {
    med = (NR % 2) ? r[(NR + 1) / 2] : (r[NR / 2] + r[NR / 2 + 1]) / 2
    printf "least us/step: A %.2f, B %.2f; B / A %.3f; median of the %d per-pair ratios %.3f\n", ma, mb, mb / ma, NR, med
  }'
