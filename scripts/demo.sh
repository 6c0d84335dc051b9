#!/usr/bin/env bash
# The demo: install, build, then invert seed 001's 2-link flexible-joint arm and the TEMSRAD
# flexible link (rigid baseline, servo-constraint DAE, stable inversion of the tip), compare rigid
# and flexible inputs, show the modes, and run the DDS service. Results go to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh -DFLEXINV_BUILD_TESTS=OFF
mkdir -p out
FX=build/clients/flexinv
echo; echo "== flexinv modes examples/models/temsrad_arm.yaml"
$FX modes examples/models/temsrad_arm.yaml
echo; echo "== flexinv modes examples/models/spong_2link.yaml"
$FX modes examples/models/spong_2link.yaml
echo; echo "== flexinv solve examples/requests/spong_rigid.yaml -o out/spong_rigid.csv"
$FX solve examples/requests/spong_rigid.yaml -o out/spong_rigid.csv
echo; echo "== flexinv solve examples/requests/temsrad_rigid.yaml -o out/temsrad_rigid.csv"
$FX solve examples/requests/temsrad_rigid.yaml -o out/temsrad_rigid.csv
echo; echo "== flexinv solve examples/requests/spong_dae.yaml -o out/spong_dae.csv   (servo-constraint DAE)"
$FX solve examples/requests/spong_dae.yaml -o out/spong_dae.csv
echo; echo "== flexinv solve examples/requests/temsrad_hub_dae.yaml -o out/temsrad_hub_dae.csv"
$FX solve examples/requests/temsrad_hub_dae.yaml -o out/temsrad_hub_dae.csv
echo; echo "== flexinv solve examples/requests/temsrad_tip_dae.yaml   (non-minimum phase: refused)"
$FX solve examples/requests/temsrad_tip_dae.yaml || true
echo; echo "== flexinv solve examples/requests/temsrad_tip_bvp.yaml -o out/temsrad_tip_bvp.csv   (stable inversion)"
$FX solve examples/requests/temsrad_tip_bvp.yaml -o out/temsrad_tip_bvp.csv
echo; echo "== flexinv compare examples/requests/temsrad_tip_bvp.yaml --methods rigid,bvp"
$FX compare examples/requests/temsrad_tip_bvp.yaml --methods rigid,bvp --csv out/temsrad_compare.csv
echo; echo "== flexinv compare examples/requests/spong_compare.yaml --csv out/spong_compare.csv"
$FX compare examples/requests/spong_compare.yaml --csv out/spong_compare.csv
echo; echo "== flexinv solve examples/requests/flexible_2link_circle.yaml -o out/flexible_2link_circle.csv"
$FX solve examples/requests/flexible_2link_circle.yaml -o out/flexible_2link_circle.csv
echo; echo "== flexinv diagnose: a lab-like recording (independent truth simulator) with hidden Coulomb friction and a torsion mode"
/usr/bin/python3 tests/truth/flexlink_truth.py --no-replay --scenario two_effects --out out/diagnose > /dev/null
$FX diagnose -q --model out/diagnose/model.yaml --data out/diagnose/data.csv \
  --report out/diagnose/round1.html --apply out/diagnose/round1.yaml | tail -4
echo "-- second round, on the model with the first finding applied:"
$FX diagnose -q --model out/diagnose/round1.yaml --data out/diagnose/data.csv \
  --report out/diagnose/round2.html --apply out/diagnose/round2.yaml | tail -4
$FX validate --model out/diagnose/round2.yaml --data out/diagnose/data.csv | tail -2 | head -1
echo "reports: out/diagnose/round1.html, out/diagnose/round2.html (open in a browser)"
echo; echo "== flexinv estimate: the tip deflection the lab does not measure, from the hub angle and the base strain (EKF)"
/usr/bin/python3 tests/truth/flexlink_truth.py --no-replay --scenario none_steps --duration 10 --out out/estimate > /dev/null
{ grep -v '^effects:' out/estimate/model.yaml; echo '  - {name: w_tip, kind: tip_deflection}'; } > out/estimate/model_w_tip.yaml
$FX estimate --model out/estimate/model_w_tip.yaml --data out/estimate/data.csv --use theta_hub,eps_base \
  -o out/estimate/estimate.csv --report out/estimate/estimate.html
/usr/bin/python3 - <<'PY'
import csv
est = list(csv.DictReader(open("out/estimate/estimate.csv")))
hid = list(csv.DictReader(open("out/estimate/hidden.csv")))
amp = max(abs(float(h["w_tip"])) for h in hid)
err = max(abs(float(e["w_tip"]) - float(h["w_tip"])) for e, h in zip(est, hid) if float(h["t"]) >= 1)
print("tip deflection: amplitude %.1f mm, estimate within %.3f mm of the truth simulator's (%.2f %%)"
      % (1e3 * amp, 1e3 * err, 100 * err / amp))
PY
echo; echo "== the DDS service on this host (domain 42): serve, request, a late controller"
rm -f out/lab.db out/lab.db-wal out/lab.db-shm
build/clients/flexinv serve --domain 42 --workers 2 --store out/lab.db --quiet &
SERVER=$!
trap 'kill $SERVER 2>/dev/null || true' EXIT
timeout 120 $FX request examples/requests/temsrad_rigid.yaml --domain 42 --trajectory-id temsrad-demo \
  -o out/temsrad_rigid_dds.csv
cmp out/temsrad_rigid.csv out/temsrad_rigid_dds.csv && echo "DDS trajectory is bit-identical to flexinv solve"
timeout 120 build/clients/flexinv-controller --domain 42 --trajectory temsrad-demo \
  --model examples/models/temsrad_arm.yaml --rate 1000
echo "-- again with an EKF in the loop (hub angle and base strain measured), estimates on flexinv/estimate:"
timeout 120 build/clients/flexinv-controller --domain 42 --trajectory temsrad-demo \
  --model examples/models/temsrad_arm.yaml --rate 1000 --observer ekf --use theta_hub,eps_base \
  --sensor-noise theta_hub=1e-5,eps_base=2e-7 | grep -E "observer|estimate w_tip|jitter"
timeout 300 $FX batch examples/batch/temsrad_grid.yaml --store out/lab.db --domain 42
$FX export out/lab.db --list
kill -TERM $SERVER; wait $SERVER || true
trap - EXIT
echo; echo "demo done: trajectories in out/, store out/lab.db"
