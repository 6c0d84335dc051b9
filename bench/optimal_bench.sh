#!/usr/bin/env bash
# `method: optimal` against the methods it must agree with, in the same run (issue #16):
#   TEMSRAD tip, 0.5 rad in 1 s with 0.5 s pre- and post-actuation (2 s at 1 kHz): optimal on the
#     path window vs bvp (stable inversion) — time, Ipopt iterations, elastic-energy objective;
#   Spong arm's tip, 2 s path + 0.5 s rest at 1 kHz: optimal with the servo over the whole horizon
#     vs dae (the same unique inverse);
#   the TEMSRAD tip again as the bare least energy (smoothing: 0, near-impulses) and with a
#     strain bound (|eps_base| <= 3e-4, active, with a soft servo constraint: inequalities and
#     the interior point's iterations), beside bvp;
#   the spline variant (parametrisation: spline, NLopt SLSQP) of the TEMSRAD tip and the Spong tip,
#     beside the transcription.
#   both again collocated at 250 Hz (collocation_rate: 250; the output still at 1 kHz, the samples
#     between nodes from the collocation's interpolation), with their inputs' distance from the
#     1 kHz grid's.
# Targets (issue #16): 0.5 s each. Replays are off (they are the same for every method).
#
#   bash bench/optimal_bench.sh [FLEXINV_BINARY] [REPEATS]
set -euo pipefail
cd "$(dirname "$0")/.."
flexinv="$(realpath "${1:-build/clients/flexinv}")"
repeats="${2:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
models="$(pwd)/examples/models"
tip="model: $models/temsrad_arm.yaml
output: theta_tip
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.5
post_actuation: 0.5
sample_rate: 1000
options: {replay: false}"
spong="model: $models/spong_2link.yaml
output: [x_tip, y_tip]
path: {type: rest_to_rest, start: [1.5, 0.2], end: [1.0, 0.8], duration: 2.0, order: 9}
post_actuation: 0.5
sample_rate: 1000
options: {replay: false}"
printf '%s\nmethod: bvp\n' "$tip" > "$work/tip_bvp.yaml"
printf '%s\nmethod: optimal\n' "$tip" > "$work/tip_optimal.yaml"
printf '%s\nmethod: optimal\noptimal: {smoothing: 0}\n' "$tip" > "$work/tip_bare.yaml"
printf '%s\nmethod: optimal\noptimal: {servo_weight: 10000, sensor_bounds: {eps_base: 3.0e-4}}\n' "$tip" > "$work/tip_bounded.yaml"
printf '%s\nmethod: dae\n' "$spong" > "$work/spong_dae.yaml"
printf '%s\nmethod: optimal\noptimal: {servo_whole_horizon: true, rest_at_end: false}\n' "$spong" > "$work/spong_optimal.yaml"
printf '%s\nmethod: optimal\noptimal: {parametrisation: spline}\n' "$tip" > "$work/tip_spline.yaml"
printf '%s\nmethod: optimal\noptimal: {collocation_rate: 250}\n' "$tip" > "$work/tip_coarse.yaml"
printf '%s\nmethod: optimal\noptimal: {servo_whole_horizon: true, rest_at_end: false, collocation_rate: 250}\n' "$spong" > "$work/spong_coarse.yaml"
printf '%s\nmethod: optimal\noptimal: {parametrisation: spline, servo_whole_horizon: true, rest_at_end: false}\n' "$spong" > "$work/spong_spline.yaml"
# Best of REPEATS solve times (the summary's solve_s) and the optimal run's extras.
. bench/solve_timing.sh
run() {
  best_solve_json "$flexinv" "$work/$1.yaml" "$repeats"
  echo "$BEST $(/usr/bin/python3 -c "import json,sys; e=json.loads(sys.argv[1])['extra']; print(int(e.get('ipopt_iterations',e.get('nlopt_evaluations',0))), e.get('objective',0), int(e.get('passes',0)))" "$JSON")"
}
read -r t_bvp _ _ < <(run tip_bvp)
read -r t_opt it_opt J_opt < <(run tip_optimal)
read -r t_smooth it_smooth _ < <(run tip_bare)
read -r t_bounded it_bounded _ < <(run tip_bounded)
read -r t_dae _ _ < <(run spong_dae)
read -r t_sopt it_sopt _ < <(run spong_optimal)
read -r t_tspl ev_tspl J_tspl ps_tspl < <(run tip_spline)
read -r t_tc it_tc _ < <(run tip_coarse)
read -r t_sc it_sc _ < <(run spong_coarse)
# The coarse inputs against the 1 kHz grid's (relative L2).
distance() {
  "$flexinv" solve "$work/$1.yaml" -o "$work/$1.csv" > /dev/null
  "$flexinv" solve "$work/$2.yaml" -o "$work/$2.csv" > /dev/null
  /usr/bin/python3 -c "import numpy as np,sys; a=np.genfromtxt(sys.argv[1],delimiter=',',names=True); b=np.genfromtxt(sys.argv[2],delimiter=',',names=True); u=[c for c in a.dtype.names if c.startswith('tau')]; A=np.vstack([a[c] for c in u]); B=np.vstack([b[c] for c in u]); print('%.2g' % (np.linalg.norm(A-B)/np.linalg.norm(B)))" "$work/$1.csv" "$work/$2.csv"
}
d_tc=$(distance tip_coarse tip_optimal)
d_sc=$(distance spong_coarse spong_optimal)
# The Spong spline takes about a minute and a half: once.
read -r t_sspl ev_sspl J_sspl ps_sspl < <(repeats=1 run spong_spline)
awk -v a="$t_opt" -v b="$t_bvp" -v i="$it_opt" -v J="$J_opt" -v c="$t_sopt" -v d="$t_dae" -v k="$it_sopt" 'BEGIN {
  printf "optimal bench (best of %s, no replay)\n", '"$repeats"';
  printf "  TEMSRAD tip, 2 s at 1 kHz:  optimal %.3f s (%d Ipopt iterations, J = %.6g)  bvp %.3f s  ratio %.0fx  target <= 0.5 s: %s\n", a, i, J, b, a / b, a <= 0.5 ? "met" : "MISSED";
  printf "  Spong tip, 2.5 s at 1 kHz:  optimal %.3f s (%d Ipopt iterations, whole horizon)  dae %.3f s  ratio %.0fx  target <= 0.5 s: %s\n", c, k, d, c / d, c <= 0.5 ? "met" : "MISSED" }'
awk -v a="$t_smooth" -v b="$t_bvp" -v i="$it_smooth" -v c="$t_bounded" -v k="$it_bounded" 'BEGIN {
  printf "  TEMSRAD tip, smoothing 0 (the bare least energy):  optimal %.3f s (%d Ipopt iterations)  ratio to bvp %.0fx\n", a, i, a / b;
  printf "  TEMSRAD tip, |eps_base| <= 3e-4 (soft servo 1e4):  optimal %.3f s (%d Ipopt iterations)  ratio to bvp %.0fx\n", c, k, c / b }'
awk -v a="$t_tspl" -v e="$ev_tspl" -v J="$J_tspl" -v p="$ps_tspl" -v o="$t_opt" -v b="$t_bvp" -v c="$t_sspl" -v f="$ev_sspl" -v q="$ps_sspl" -v so="$t_sopt" -v d="$t_dae" 'BEGIN {
  printf "  TEMSRAD tip, spline (40 coefficients, band 1e-3):  %.3f s (%d NLopt evaluations, %d pass, J = %.6g)  transcription %.3f s (ratio %.2f)  bvp ratio %.0fx\n", a, e, p, J, o, a / o, a / b;
  printf "  Spong tip, spline (whole horizon, band 1e-3):  %.3f s (%d NLopt evaluations, %d passes)  transcription %.3f s (ratio %.1f)  dae ratio %.0fx\n", c, f, q, so, c / so, c / d }'
awk -v a="$t_tc" -v i="$it_tc" -v da="$d_tc" -v o="$t_opt" -v c="$t_sc" -v k="$it_sc" -v dc="$d_sc" -v so="$t_sopt" 'BEGIN {
  printf "  TEMSRAD tip, collocated at 250 Hz (output 1 kHz):  %.3f s (%d Ipopt iterations; inputs %s from the 1 kHz grid'"'"'s)  1 kHz grid %.3f s  target <= 0.5 s: %s\n", a, i, da, o, a <= 0.5 ? "met" : "MISSED";
  printf "  Spong tip, collocated at 250 Hz (output 1 kHz):  %.3f s (%d Ipopt iterations; inputs %s from the 1 kHz grid'"'"'s)  1 kHz grid %.3f s  target <= 0.5 s: %s\n", c, k, dc, so, c <= 0.5 ? "met" : "MISSED" }'
