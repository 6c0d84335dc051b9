#!/usr/bin/env bash
# The controller's loop with and without an observer (issue #21): a server on loopback domain 128,
# the TEMSRAD rigid trajectory (2 s), flexinv-controller at 1 and 4 kHz without an observer
# (the same-run baseline), with the EKF and with the high-gain observer on theta_hub and eps_base
# (publishing at 100 Hz): loop jitter (wake-up lateness) mean / p99 / max, the observer's time in
# the tick, allocations in the loop.
#
#   bash bench/observer_bench.sh [BUILD_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
build="$(realpath "${1:-build}")"
work="$(mktemp -d)"
dom=128
"$build/clients/flexinv" serve --domain $dom > "$work/server.log" 2>&1 &
srv=$!
trap 'kill $srv 2>/dev/null; wait $srv 2>/dev/null; rm -rf "$work"' EXIT
"$build/clients/flexinv" request examples/requests/temsrad_rigid.yaml --domain $dom \
  --trajectory-id bench-observer --quiet > "$work/request.log"
printf "%-10s %6s %12s %12s %12s %14s %14s %7s\n" observer rate_hz jitter_mean jitter_p99 jitter_max \
  step_mean_us step_p99_us allocs
for rate in 1000 4000; do
  for obs in none ekf high_gain; do
    args=()
    [[ $obs == none ]] || args=(--observer "$obs" --use theta_hub,eps_base
                                --sensor-noise theta_hub=1e-5,eps_base=2e-7)
    "$build/clients/flexinv-controller" --domain $dom --trajectory bench-observer \
      --model examples/models/temsrad_arm.yaml --rate $rate "${args[@]}" --json > "$work/c.json"
    /usr/bin/python3 - "$work/c.json" "$obs" "$rate" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); o = j.get("observer", {}).get("step_us", {})
print("%-10s %6s %12.1f %12.1f %12.1f %14s %14s %7d" % (sys.argv[2], sys.argv[3], j["jitter_us"]["mean"],
      j["jitter_us"]["p99"], j["jitter_us"]["max"], "%.1f" % o["mean"] if o else "-",
      "%.1f" % o["p99"] if o else "-", j["allocations_in_loop"]))
PY
  done
done
