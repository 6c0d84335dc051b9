#!/usr/bin/env bash
# Builds and runs the benchmarks (not part of the test suite); prints Google Benchmark's table.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh -DFLEXINV_BUILD_BENCH=ON
build/bench/flexinv_bench --benchmark_counters_tabular=true "$@"
build/bench/flexinv_service_bench build/clients/flexinv
build/bench/flexinv_bvp_bench bench
bash bench/diagnose_bench.sh build/clients/flexinv
bash bench/observer_bench.sh build
