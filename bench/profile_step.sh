#!/usr/bin/env bash
# Where the instructions of one 10 ms lumbar-spine step go: callgrind on `sim-tool bench-step`
# (release build), collecting only inside `sim::step`, printed as inclusive instructions per step
# for the step's stages. Usage: bench/profile_step.sh [SIM_TOOL] [STEPS]
# (default target/release/sim-tool, 400 steps; needs valgrind).
set -euo pipefail
tool=${1:-target/release/sim-tool}
steps=${2:-400}
out=$(mktemp /tmp/callgrind.step.XXXXXX)
valgrind --tool=callgrind --callgrind-out-file="$out" --toggle-collect='sim::integrator::step*' \
    "$tool" bench-step --model lumbar-spine --steps "$steps" >/dev/null 2>&1
callgrind_annotate --inclusive=yes --threshold=100 "$out" 2>/dev/null |
    awk -v steps="$steps" '
    /PROGRAM TOTALS/ { gsub(",", "", $1); total = $1 }
    /:sim::/ && /\[/ {
        n = $1; gsub(",", "", n)
        name = $0; sub(/.*:sim::/, "sim::", name); sub(/ \[.*/, "", name)
        if (!(name in seen)) { seen[name] = 1; order[++k] = name; val[name] = n }
    }
    /:(exp|tanh|__expm1_fma|__memset[a-z0-9_]*|memcpy[a-z0-9_@.]*|__memmove[a-z0-9_]*|log|sincos|atan2|acos|asin|sqrt)[@ ]/ {
        n = $1; gsub(",", "", n)
        name = $0; sub(/.*:/, "", name); sub(/ \[.*/, "", name)
        if (!(name in seen)) { seen[name] = 1; order[++k] = name; val[name] = n }
    }
    END {
        printf "| function (inclusive) | instructions per step | share |\n|---|---:|---:|\n"
        for (i = 1; i <= k; i++) {
            nm = order[i]
            printf "| `%s` | %d | %.1f %% |\n", nm, val[nm] / steps, 100 * val[nm] / total
        }
        printf "| total per step | %d | 100 %% |\n", total / steps
    }'
rm -f "$out"
