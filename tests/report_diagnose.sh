#!/usr/bin/env bash
# End-to-end check of the diagnosis report: a truth-simulator recording with a hidden extra mode,
# `flexinv diagnose --report` and `flexinv validate --report`, then each page in headless
# Chromium (tests/report_check.sh): no console error, every chart drawn (3 per compared channel:
# 3 sensors and the hub's torque balance).
#
#   bash tests/report_diagnose.sh FLEXINV_BINARY WORK_DIR
set -euo pipefail
flexinv="${1:?usage: report_diagnose.sh FLEXINV_BINARY WORK_DIR}"
work="${2:?usage: report_diagnose.sh FLEXINV_BINARY WORK_DIR}"
here="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$work"
/usr/bin/python3 "$here/truth/flexlink_truth.py" --no-replay --scenario extra_mode \
  --out "$work" > "$work/generator.log"
"$flexinv" diagnose -q --model "$work/model.yaml" --data "$work/data.csv" \
  --report "$work/diagnose.html" --apply "$work/applied.yaml" > "$work/diagnose.txt"
grep -q "^verdict: extra_mode" "$work/diagnose.txt" || { cat "$work/diagnose.txt"; exit 1; }
grep -q '"verdict":"extra_mode"' "$work/diagnose.html"
bash "$here/report_check.sh" "$work/diagnose.html" --expect 12
"$flexinv" validate --model "$work/applied.yaml" --data "$work/data.csv" --report "$work/validate.html" > /dev/null
bash "$here/report_check.sh" "$work/validate.html" --expect 12
