#!/bin/bash
# The request→reply overhead beside what this machine charges for waking a thread, in the same
# run (issue #22: ≤ 1 ms at 1 MB). A request's way wakes five sleeping threads: the server's DDS
# receive thread, its server thread, the client's DDS thread and the client's calling thread in
# turn, and the worker process, told by the receive thread as it hands the request on (so that
# wake-up overlaps the server thread's); the server thread waits awake for a large result that
# the worker announced. On a VM whose idle vCPUs halt at once, each wake-up costs what the
# hypervisor takes to run the vCPU again.
#
#   bash bench/wakeup_bench.sh [BUILD_DIR] [SIZES]     (root or perf_event_paranoid ≤ 1; Debian's
#                                                      `perf`, from linux-perf)
#
# Runs the service benchmark's overhead section (SIZES bytes, default 10000,1000000) under
# `perf sched record` and prints its table, then `perf sched latency` for the flexinv processes:
# the mean delay from a thread's wake-up to its running, over every wake-up of the run (perf's
# own tracing adds to that run's overhead: compare it with a run of the service bench alone).
set -euo pipefail
BUILD=${1:-build}
SIZES=${2:-10000,1000000}
command -v perf >/dev/null || { echo "wakeup_bench: needs perf (apt-get install linux-perf)" >&2; exit 2; }
[ -x "$BUILD/bench/flexinv_service_bench" ] ||
  { echo "wakeup_bench: $BUILD/bench/flexinv_service_bench missing (configure with -DFLEXINV_BUILD_BENCH=ON)" >&2; exit 2; }
DATA=$(mktemp /tmp/flexinv-wakeup.XXXXXX)
trap 'rm -f "$DATA"' EXIT
FLEXINV_BENCH_SIZES=$SIZES FLEXINV_BENCH_REPS=${FLEXINV_BENCH_REPS:-9} \
  perf sched record -q -o "$DATA" -- \
  "$BUILD/bench/flexinv_service_bench" "$BUILD/clients/flexinv" --only overhead 2>/dev/null |
  grep -E '^\|'
echo
echo "scheduling delay of this run (perf sched latency: wake-up to running, per wake-up):"
perf sched latency -i "$DATA" 2>/dev/null |
  awk -F'|' '/flexinv/ { gsub(/ +/, " "); gsub(/avg: |max: /, ""); printf "  %-24s switches %6s   mean delay%s  max delay%s\n", $1, $3, $4, $5 }'
