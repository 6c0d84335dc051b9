#!/usr/bin/env bash
# Seed 002's comparison end to end (issue #20): `flexinv compare` of the rigid and the flexible
# inverse of the Sawyer request through the joint position controllers (motor-position commands,
# examples/requests/sawyer_pd_dae.yaml), its CSV drawn by scripts/compare_figure.py, the page
# checked in headless Chromium (tests/report_check.sh: 3 command charts and the error chart).
# Physics asserted on the way: the flexible commands track the hand to 1e-6 m through the closed
# loop, the rigid ones leave more than 1 mm of residual vibration and start later.
#
#   bash tests/report_compare.sh FLEXINV_BINARY WORK_DIR
set -euo pipefail
flexinv="${1:?usage: report_compare.sh FLEXINV_BINARY WORK_DIR}"
work="${2:?usage: report_compare.sh FLEXINV_BINARY WORK_DIR}"
here="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$work"
req="$here/../examples/requests/sawyer_pd_dae.yaml"
"$flexinv" compare "$req" --methods rigid,dae --csv "$work/compare.csv" --json > "$work/compare.json"
/usr/bin/python3 - "$work/compare.json" "$work/compare.csv" <<'PY'
import csv, json, sys
d = {m["method"]: m for m in json.load(open(sys.argv[1]))["methods"]}
assert d["dae"]["tracking_error_max"] < 1e-6, d["dae"]
assert d["rigid"]["residual_vibration"] > 1e-3, d["rigid"]
# The flexible command of j0 leaves rest before the rigid one (seed 002: "start slightly earlier").
rows = list(csv.DictReader(open(sys.argv[2])))
def first_move(col):
    y0 = float(rows[0][col])
    return next(float(r["t"]) for r in rows if abs(float(r[col]) - y0) > 1e-4)
assert first_move("dae_qc_j0") < first_move("rigid_qc_j0"), (first_move("dae_qc_j0"), first_move("rigid_qc_j0"))
print("compare: dae track max %.2e m, rigid residual vibration %.2e m" %
      (d["dae"]["tracking_error_max"], d["rigid"]["residual_vibration"]))
PY
/usr/bin/python3 "$here/../scripts/compare_figure.py" "$work/compare.csv" -o "$work/compare.html" \
  --title "Sawyer: rigid vs flexible motor commands"
bash "$here/report_check.sh" "$work/compare.html" --expect 4
