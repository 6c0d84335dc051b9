#!/usr/bin/env bash
# Seed 002's flexible-joint Sawyer (issue #20), examples/requests/sawyer_*.yaml: 2.5 s of the
# oscillating path at 500 Hz, replays off, best of REPEATS, with the rigid inversion of the same
# request as the same-run baseline: dae (target 20 ms) and optimal (target 2 s; exact Hessians,
# as the shipped request; and collocated at 100 Hz, `collocation_rate: 100`, output still at
# 500 Hz).
#
#   bash bench/sawyer_bench.sh [FLEXINV_BINARY] [REPEATS]
set -euo pipefail
cd "$(dirname "$0")/.."
flexinv="$(realpath "${1:-build/clients/flexinv}")"
repeats="${2:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
. bench/solve_timing.sh
for m in rigid dae optimal; do bench_request "examples/requests/sawyer_$m.yaml" "$work/$m.yaml"; done
sed 's/^optimal: {\(.*\)}/optimal: {\1, collocation_rate: 100}/' "$work/optimal.yaml" > "$work/coarse.yaml"
grep -q "collocation_rate: 100" "$work/coarse.yaml"
read -r t_rigid _ < <(best_solve "$flexinv" "$work/rigid.yaml" "$repeats")
read -r t_dae _ < <(best_solve "$flexinv" "$work/dae.yaml" "$repeats")
read -r t_opt n_opt < <(best_solve "$flexinv" "$work/optimal.yaml" 1)
read -r t_coarse n_coarse < <(best_solve "$flexinv" "$work/coarse.yaml" "$repeats")
awk -v r="$t_rigid" -v d="$t_dae" -v o="$t_opt" -v n="$n_opt" -v c="$t_coarse" -v k="$n_coarse" 'BEGIN {
  printf "sawyer bench (3 elastic joints, 2.5 s at 500 Hz, no replay, best of '"$repeats"'; optimal once)\n";
  printf "  rigid    %.4f s\n", r;
  printf "  dae      %.4f s  ratio %.1fx rigid  target <= 0.02 s: %s\n", d, d / r, d <= 0.02 ? "met" : "MISSED";
  printf "  optimal  %.2f s (%d Ipopt iterations)  ratio %.0fx rigid  target <= 2 s: %s\n", o, n, o / r, o <= 2 ? "met" : "MISSED";
  printf "  optimal collocated at 100 Hz  %.2f s (%d Ipopt iterations)  ratio %.0fx rigid  target <= 2 s: %s\n", c, k, c / r, c <= 2 ? "met" : "MISSED" }'
