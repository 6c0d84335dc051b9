#!/usr/bin/env bash
# The lambda robot (seed 000, issue #19), lambda_model1, 1 kHz output, replays off, best of
# REPEATS (optimal: of 2), with the rigid inversion of the same request as the same-run baseline:
#   seed 000's line at 0.3 of its size (examples/requests/lambda_line_bvp.yaml: the largest part
#     of it the end-effector output is invertible for) by bvp — target 200 ms per solve;
#   the full line (0.3 m, 1.24 m/s) by optimal (examples/requests/lambda_line_optimal.yaml: exact
#     Hessians, 200 Hz collocation) — target 5 s — and by rigid (bvp does not get past 0.31 of
#     it: docs/requests.md).
#
#   bash bench/lambda_bench.sh [FLEXINV_BINARY] [REPEATS]
set -euo pipefail
cd "$(dirname "$0")/.."
flexinv="$(realpath "${1:-build/clients/flexinv}")"
repeats="${2:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
. bench/solve_timing.sh
bench_request examples/requests/lambda_line_bvp.yaml "$work/bvp.yaml"
sed -e 's/^method: bvp/method: rigid/' -e '/^bvp:/d' "$work/bvp.yaml" > "$work/rigid.yaml"
bench_request examples/requests/lambda_line_optimal.yaml "$work/full_optimal.yaml"
sed -e 's/^method: optimal/method: rigid/' -e '/^optimal:/d' "$work/full_optimal.yaml" > "$work/full_rigid.yaml"
run() { best_solve "$flexinv" "$work/$1.yaml" "$2"; }
read -r t_rigid _ < <(run rigid "$repeats")
read -r t_bvp n_bvp < <(run bvp "$repeats")
read -r t_full _ < <(run full_rigid "$repeats")
read -r t_opt n_opt < <(run full_optimal 2)
awk -v r="$t_rigid" -v b="$t_bvp" -v n="$n_bvp" -v f="$t_full" -v o="$t_opt" -v k="$n_opt" 'BEGIN {
  printf "lambda robot bench (model-1, 1 kHz, no replay, best of '"$repeats"'; optimal of 2)\n";
  printf "  line at 0.3 size:  bvp %.3f s (%d nodes)  rigid %.4f s  ratio %.0fx  target <= 0.2 s: %s\n", b, n, r, b / r, b <= 0.2 ? "met" : "MISSED";
  printf "  full line:  optimal %.2f s (%d Ipopt iterations)  rigid %.4f s  ratio %.0fx  target <= 5 s: %s\n", o, k, f, o / f, o <= 5 ? "met" : "MISSED" }'
