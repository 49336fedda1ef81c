#!/usr/bin/env bash
# Do two CPUs of this machine share their caches (hardware threads of one core)? A VM may show
# its vCPUs as separate cores (`lscpu`: one thread per core) while they are two threads of one
# physical core; then a second process or thread gets far less than a second core's worth, and
# the "both cores" rows of bench/physics_vs_mujoco.py compare how well each simulator shares a
# core. Builds bench/shared_caches.c with gcc and runs it on CPUs A and B (default 0 and 1):
# buffers that fit a cache level once but not twice slow down when both CPUs chase at once only
# if the level is shared. Usage: bench/shared_caches.sh [CPU_A CPU_B]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=$(mktemp /tmp/shared_caches.XXXXXX)
trap 'rm -f "$bin"' EXIT
gcc -O2 -pthread -o "$bin" "$here/shared_caches.c"
"$bin" "${1:-0}" "${2:-1}" 40000000 8 20 200 400 2048
