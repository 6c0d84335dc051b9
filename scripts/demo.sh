#!/usr/bin/env bash
# The demo: install, build, then invert seed 001's 2-link flexible-joint arm and the TEMSRAD
# flexible link (rigid baseline), and show their modes. Results go to out/.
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
echo; echo "== flexinv solve examples/requests/flexible_2link_circle.yaml -o out/flexible_2link_circle.csv"
$FX solve examples/requests/flexible_2link_circle.yaml -o out/flexible_2link_circle.csv
echo; echo "demo done: trajectories in out/"
