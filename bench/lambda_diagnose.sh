#!/usr/bin/env bash
# Seed 000's model improvement as a diagnosis (issue #19; about 10 minutes on this machine):
# model-1's rigid inverse of a figure-eight (4 loops, a = 0.08 m, 0.6 m/s) played into model-2
# (the "real robot"), the drives, one strain gauge and the end-effector recorded with noise, and
# `flexinv diagnose` of model-1 against the first 2.5 s. Prints the ranking; the top finding was
# bodies[long].E lowered by 1.5 % (docs/diagnose.md, *Test data*).
#
#   bash bench/lambda_diagnose.sh [FLEXINV_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
flexinv="$(realpath "${1:-build/clients/flexinv}")"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cat > "$work/excite.yaml" <<YAML
model: $(pwd)/examples/models/lambda_model1.yaml
method: rigid
output: [ee_x, ee_y]
path: {type: figure_eight, center: [0.5, 0.8660], a: 0.08, loops: 4, max_speed: 0.6, accel_time: 0.3}
post_actuation: 1.0
sample_rate: 1000
YAML
"$flexinv" solve "$work/excite.yaml" -o "$work/u1.csv" > /dev/null
cut -d, -f1-3 "$work/u1.csv" > "$work/u.csv"
"$flexinv" simulate examples/models/lambda_model2.yaml -i "$work/u.csv" -o "$work/sim.csv" --interp cubic
/usr/bin/python3 scripts/add_noise.py "$work/sim.csv" "$work/rec.csv" --seed 1 t=0 F1=0.05 F2=0.05 \
  drive1=2e-6 drive2=2e-6 strain_below=2e-7 ee_x=2e-4 ee_y=2e-4
time "$flexinv" diagnose --model examples/models/lambda_model1.yaml --data "$work/rec.csv" --to 2.5 --block 0.1
