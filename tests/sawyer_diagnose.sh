#!/usr/bin/env bash
# diagnose on the spatial arm (issue #20): the Sawyer through its joint controllers with one
# spring off its nominal 843 N m/rad (a softer j1, a stiffer j3), driven by the nominal model's
# commands, recorded with noise (motor and link angles, hand position; flexinv simulate is the
# plant here, not an independent simulator: a consistency check of the fit on 3D arms). The
# top finding must be that spring, within 2 % of the truth.
#
#   bash tests/sawyer_diagnose.sh FLEXINV_BINARY WORK_DIR
set -euo pipefail
flexinv="${1:?usage: sawyer_diagnose.sh FLEXINV_BINARY WORK_DIR}"
work="${2:?usage: sawyer_diagnose.sh FLEXINV_BINARY WORK_DIR}"
root="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$work/urdf"
cp "$root/examples/models/urdf/sawyer.urdf" "$work/urdf/"
"$flexinv" solve "$root/examples/requests/sawyer_pd_dae.yaml" -o "$work/cmd.csv" > /dev/null
cut -d, -f1-4 "$work/cmd.csv" > "$work/u.csv"
for case in "right_j1 600 1" "right_j3 1100 2"; do
  read -r joint k seed <<< "$case"
  sed "s/$joint: {type: elastic, stiffness: 843/$joint: {type: elastic, stiffness: $k/" \
    "$root/examples/models/sawyer_3dof_pd.yaml" > "$work/truth.yaml"
  grep -q "stiffness: $k" "$work/truth.yaml"
  "$flexinv" simulate "$work/truth.yaml" -i "$work/u.csv" -o "$work/sim.csv" --interp cubic > /dev/null
  /usr/bin/python3 "$root/scripts/add_noise.py" "$work/sim.csv" "$work/rec.csv" --seed "$seed" \
    t=0 qc_j0=0 qc_j1=0 qc_j3=0 q_M0=1e-5 q_M1=1e-5 q_M3=1e-5 q_L0=1e-5 q_L1=1e-5 q_L3=1e-5 \
    hand_x=1e-4 hand_y=1e-4 hand_z=1e-4
  "$flexinv" diagnose -q --json --model "$root/examples/models/sawyer_3dof_pd.yaml" \
    --data "$work/rec.csv" > "$work/diag.json"
  /usr/bin/python3 - "$work/diag.json" "$joint" "$k" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
name, k = f"joints[{sys.argv[2]}].stiffness", float(sys.argv[3])
top = d["findings"][0]
assert d["verdict"] == top["effect"], (d["verdict"], top["effect"])
fit = top["parameters"]
assert name in fit, f"top finding {top['effect']} does not fit {name}"
assert abs(fit[name] - k) < 0.02 * k, (fit[name], k)
print(f"diagnose: {top['effect']} = {fit[name]:.1f} (truth {k:g}), explained {top['explained']:.3f}")
PY
done
