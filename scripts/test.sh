#!/usr/bin/env bash
# Installs, builds and runs every test (ctest). Used by .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh -DFLEXINV_BUILD_TESTS=ON -DFLEXINV_BUILD_BENCH=OFF
# Segments left in /dev/shm by a crashed Fast DDS process would confuse later runs.
command -v fastdds >/dev/null && fastdds shm clean >/dev/null 2>&1 || true
cd build
ctest --output-on-failure -j "$(nproc)" --timeout 600
