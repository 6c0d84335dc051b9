#!/usr/bin/env bash
# Diagnosis speed: a 20 s recording at 1 kHz with 4 sensors (theta_hub, eps_base, eps_mid, a_tip)
# and two hidden effects, from the truth simulator. Target: diagnose in <= 30 s on this machine.
# Baseline measured in the same run: one `validate` of the same model and data (one comparison);
# the ratio says how many comparisons' worth the fits cost.
#
#   bash bench/diagnose_bench.sh [FLEXINV_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
flexinv="${1:-build/clients/flexinv}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
/usr/bin/python3 tests/truth/flexlink_truth.py --no-replay --scenario two_effects --duration 20 --out "$work" > /dev/null
now() { date +%s.%N; }
t0=$(now); "$flexinv" validate --model "$work/model.yaml" --data "$work/data.csv" > /dev/null; t1=$(now)
"$flexinv" diagnose -q --model "$work/model.yaml" --data "$work/data.csv" > "$work/out.txt"; t2=$(now)
verdict=$(grep "^verdict:" "$work/out.txt")
awk -v v="$t1 $t0" -v d="$t2 $t1" -v verdict="$verdict" 'BEGIN {
  split(v, a, " "); split(d, b, " "); tv = a[1] - a[2]; td = b[1] - b[2];
  printf "diagnose bench: 20 s at 1 kHz, 4 sensors, 20001 rows (%s)\n", verdict;
  printf "  validate (baseline)  %8.3f s\n  diagnose             %8.3f s   (%.0fx validate; target <= 30 s: %s)\n",
         tv, td, td / tv, td <= 30 ? "met" : "MISSED" }'
