#!/usr/bin/env bash
# Where the instructions of one 10 ms lumbar-spine step go: callgrind on `sim-tool bench-step`
# (release build), collecting only inside `sim::integrator::step` (the input check, then
# `step_in_range`, which the compiler inlines into it; a pattern that matched both would toggle
# collection on in the one and off again in the other), printed as inclusive instructions per
# step for the step's stages. The script stops with an error when nothing was collected (e.g. when
# the function was renamed or inlined away). Usage: bench/profile_step.sh [SIM_TOOL] [STEPS]
# (default target/release/sim-tool, 400 steps; needs valgrind).
set -euo pipefail
tool=${1:-target/release/sim-tool}
steps=${2:-400}
out=$(mktemp /tmp/callgrind.step.XXXXXX)
valgrind --tool=callgrind --callgrind-out-file="$out" --toggle-collect='sim::integrator::step' \
    "$tool" bench-step --model lumbar-spine --steps "$steps" >/dev/null 2>&1
if ! grep -qE '^summary: [1-9]' "$out"; then
    echo "profile_step.sh: nothing collected inside sim::integrator::step" >&2
    rm -f "$out"
    exit 1
fi
# A function's inclusive cost is split over entries "FILE:FUNCTION" (FILE being each source file
# whose code was inlined into it); the entry of the file it is called as holds the whole cost,
# so take the largest entry per function name.
callgrind_annotate --inclusive=yes --threshold=100 --show-percs=no "$out" 2>/dev/null |
    awk -v steps="$steps" '
    /PROGRAM TOTALS/ { gsub(",", "", $1); total = $1; next }
    $1 ~ /^[0-9,]+$/ && $2 ~ /:/ {
        n = $1; gsub(",", "", n)
        name = $2; sub(/^[^:]*:/, "", name)
        if (name !~ /^(sim::|exp|tanh|__expm1|__memset|__memmove|memcpy|log|sincos|__sincos|atan2|__ieee754|acos|asin)/) next
        if (!(name in val)) order[++k] = name
        if (n + 0 > val[name] + 0) val[name] = n
    }
    END {
        for (i = 1; i <= k; i++) {
            nm = order[i]
            if (val[nm] / steps < 500) continue
            printf "%d\t| `%s` | %d | %.1f %% |\n", val[nm], nm, val[nm] / steps, 100 * val[nm] / total
        }
        printf "%d\t| total per step | %d | 100 %% |\n", total + 1, total / steps
    }' | sort -n -r | cut -f2- | { printf "| function (inclusive) | instructions per step | share |\n|---|---:|---:|\n"; cat; }
rm -f "$out"
