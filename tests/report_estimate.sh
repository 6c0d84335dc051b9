#!/usr/bin/env bash
# flexinv estimate's HTML report in headless Chromium (issue #21): a truth-simulator recording of
# the single link, the tip deflection estimated from the hub angle and the base strain; the page
# draws every chart it expects (measured, estimated ±3σ and model signals; the unmeasured w_tip
# with its estimate only) and carries the estimate's summary.
#
#   bash tests/report_estimate.sh FLEXINV_BINARY WORK_DIR
set -euo pipefail
bin="${1:?usage: report_estimate.sh FLEXINV_BINARY WORK_DIR}"
work="${2:?usage: report_estimate.sh FLEXINV_BINARY WORK_DIR}"
src="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$work"
/usr/bin/python3 "$src/tests/truth/flexlink_truth.py" --no-replay --scenario none_steps --seed 4 \
  --duration 8 --out "$work/rec" > "$work/generator.log"
# the recording's nominal model, with the tip deflection (not measured) as a sensor
grep -v '^effects:' "$work/rec/model.yaml" > "$work/model.yaml"
echo '  - {name: w_tip, kind: tip_deflection}' >> "$work/model.yaml"
"$bin" estimate --model "$work/model.yaml" --data "$work/rec/data.csv" --use theta_hub,eps_base \
  -o "$work/estimate.csv" --report "$work/estimate.html" | tee "$work/estimate.log"
grep -q '"estimated_sigma"' "$work/estimate.html" || { echo "no ±σ series in the report" >&2; exit 1; }
grep -q '"w_tip"' "$work/estimate.html" || { echo "no w_tip in the report" >&2; exit 1; }
# validate's channels (eps_base, eps_mid, a_tip and the hub's torque balance: time, residual and
# spectrum each) and the time charts of theta_hub (it drives validate's model: measured and
# estimated) and of w_tip (not measured: its estimate only)
bash "$src/tests/report_check.sh" "$work/estimate.html" --expect 14
