#!/usr/bin/env bash
# Behaviour check for refactorings: runs every shipped example through two builds of flexinv and
# compares what they write byte for byte — every request's `solve` CSV (and its exit code and
# error text), `compare` CSVs, `modes --json` of every model, and (with --diagnose) a diagnosis
# of a truth-simulator recording as JSON (timings removed).
#
#   bash scripts/check_outputs.sh                    # reference: commit $FLEXINV_REF (default below)
#   bash scripts/check_outputs.sh --ref-bin PATH     # reference: an existing flexinv binary
#   options: --new-bin PATH (default build/clients/flexinv), --diagnose, --keep DIR,
#            --tolerance REL: CSVs that differ pass if every value is within REL of its column's
#            largest magnitude (the largest relative difference of each is printed)
#
# The reference commit is built once into build-ref/ (a git worktree in .ref-worktree/).
# Exit code 0: identical; 1: a difference (listed); 2: usage or build error.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
REF_COMMIT=${FLEXINV_REF:-a22a834}  # the last commit before issue #14's restructuring
REF_BIN="" NEW_BIN="$ROOT/build/clients/flexinv" DIAG=0 KEEP="" TOL=""
while [ $# -gt 0 ]; do
  case "$1" in
    --ref-bin) REF_BIN=$(realpath "$2"); shift 2 ;;
    --new-bin) NEW_BIN=$(realpath "$2"); shift 2 ;;
    --diagnose) DIAG=1; shift ;;
    --keep) KEEP="$2"; shift 2 ;;
    --tolerance) TOL="$2"; shift 2 ;;
    *) echo "check_outputs: unknown argument $1" >&2; exit 2 ;;
  esac
done
if [ -z "$REF_BIN" ]; then
  if [ ! -x build-ref/clients/flexinv ]; then
    echo "check_outputs: building the reference commit $REF_COMMIT into build-ref/ ..."
    [ -d .ref-worktree ] || git worktree add --detach .ref-worktree "$REF_COMMIT" >/dev/null
    cmake -S .ref-worktree -B build-ref -DCMAKE_BUILD_TYPE=Release -DFLEXINV_BUILD_TESTS=OFF \
      -DFLEXINV_BUILD_BENCH=OFF >/dev/null
    cmake --build build-ref -j "$(nproc)" --target flexinv >/dev/null
  fi
  REF_BIN="$ROOT/build-ref/clients/flexinv"
fi
[ -x "$REF_BIN" ] && [ -x "$NEW_BIN" ] || { echo "check_outputs: missing binary" >&2; exit 2; }
OUT=${KEEP:-$(mktemp -d)}
mkdir -p "$OUT/ref" "$OUT/new"

# Runs one command line (with {BIN} and {OUT}) for both builds; stdout is kept only when asked.
run_both() {  # name keep_stdout command...
  local name=$1 keep=$2; shift 2
  for side in ref new; do
    local bin=$REF_BIN; [ $side = new ] && bin=$NEW_BIN
    local cmd=("${@//\{BIN\}/$bin}")
    cmd=("${cmd[@]//\{OUT\}/$OUT/$side}")
    set +e
    if [ "$keep" = 1 ]; then "${cmd[@]}" > "$OUT/$side/$name.stdout" 2> "$OUT/$side/$name.stderr"
    else "${cmd[@]}" > /dev/null 2> "$OUT/$side/$name.stderr"; fi
    echo $? > "$OUT/$side/$name.rc"
    set -e
  done
}

for req in examples/requests/*.yaml; do
  n=solve_$(basename "$req" .yaml)
  run_both "$n" 0 {BIN} solve "$req" -o "{OUT}/$n.csv"
done
run_both compare_spong 0 {BIN} compare examples/requests/spong_compare.yaml --csv "{OUT}/compare_spong.csv"
run_both compare_temsrad 0 {BIN} compare examples/requests/temsrad_tip_bvp.yaml \
  --methods rigid,dae,bvp --csv "{OUT}/compare_temsrad.csv"
for m in examples/models/*.yaml; do
  run_both "modes_$(basename "$m" .yaml)" 1 {BIN} modes "$m" --json
done
if [ $DIAG = 1 ]; then
  /usr/bin/python3 tests/truth/flexlink_truth.py --no-replay --scenario two_effects \
    --out "$OUT/truth" > /dev/null
  run_both diagnose_two_effects 1 {BIN} diagnose -q --model "$OUT/truth/model.yaml" \
    --data "$OUT/truth/data.csv" --json
  for side in ref new; do  # wall-clock numbers differ between any two runs
    sed -i -E 's/"(wall_time_s|time_s|elapsed_s)": [^,}]*/"\1": 0/g' \
      "$OUT/$side/diagnose_two_effects.stdout"
  done
fi

status=0 count=0
for f in "$OUT"/ref/*; do
  b=$(basename "$f"); count=$((count + 1))
  if ! cmp -s "$f" "$OUT/new/$b"; then
    if [ -n "$TOL" ] && [ "${b##*.}" = csv ] &&
       /usr/bin/python3 - "$f" "$OUT/new/$b" "$TOL" <<'PY'
import sys
import numpy as np
a = np.genfromtxt(sys.argv[1], delimiter=",", names=True)
b = np.genfromtxt(sys.argv[2], delimiter=",", names=True)
if a.dtype.names != b.dtype.names or a.shape != b.shape:
    print(f"  {sys.argv[1]}: columns or rows differ"); sys.exit(1)
worst, where = 0.0, ""
for c in a.dtype.names:
    scale = max(np.max(np.abs(a[c])), 1e-300)
    d = float(np.max(np.abs(a[c] - b[c]))) / scale
    if d > worst: worst, where = d, c
print(f"  within tolerance: largest relative difference {worst:.2e} (column {where})")
sys.exit(0 if worst <= float(sys.argv[3]) else 1)
PY
    then echo "close: $b"; else echo "DIFFERENT: $b"; status=1; fi
  fi
done
[ -z "$KEEP" ] && rm -rf "$OUT"
[ $status = 0 ] && echo "check_outputs: all $count outputs byte-identical${TOL:+ or within $TOL} ($REF_BIN vs $NEW_BIN)"
exit $status
