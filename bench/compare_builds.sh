#!/usr/bin/env bash
# Two builds' benchmarks in one run on one machine, alternating ref and new in every round:
# residual + Jacobians of every example model, one servo evaluation, the rigid and dae inversions
# (bench_models), the stable inversion's dichotomy and invert (bvp_bench), and the diagnosis of
# a 20 s recording (diagnose_bench's recording). Prints medians over the rounds and new/ref.
#
#   bash bench/compare_builds.sh REF_BUILD NEW_BUILD [ROUNDS]
# e.g. REF_BUILD = a build of the commit before a refactoring (its bench/ and clients/ targets).
set -euo pipefail
cd "$(dirname "$0")/.."
REF=$(realpath "${1:?reference build directory}")
NEW=$(realpath "${2:?new build directory}")
ROUNDS=${3:-3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
/usr/bin/python3 tests/truth/flexlink_truth.py --no-replay --scenario two_effects --duration 20 \
  --out "$work/rec" > /dev/null
for r in $(seq "$ROUNDS"); do
  for side in ref new; do
    b=$REF; [ $side = new ] && b=$NEW
    "$b/bench/flexinv_bench" --benchmark_filter='ResidualJacobian|ServoConstraints|Invert' \
      --benchmark_format=json --benchmark_min_time=0.3 > "$work/models_${side}_$r.json" 2>/dev/null
    "$b/bench/flexinv_bvp_bench" bench > "$work/bvp_${side}_$r.txt" 2>/dev/null
    t0=$(date +%s.%N)
    "$b/clients/flexinv" diagnose -q --model "$work/rec/model.yaml" --data "$work/rec/data.csv" \
      > /dev/null
    t1=$(date +%s.%N)
    echo "$t0 $t1" > "$work/diag_${side}_$r.txt"
  done
  echo "compare_builds: round $r of $ROUNDS done" >&2
done
/usr/bin/python3 - "$work" "$ROUNDS" <<'PY'
import json, re, statistics, sys
work, rounds = sys.argv[1], int(sys.argv[2])
rows = {}
def add(name, side, value):
    rows.setdefault(name, {"ref": [], "new": []})[side].append(value)
for r in range(1, rounds + 1):
    for side in ("ref", "new"):
        for b in json.load(open(f"{work}/models_{side}_{r}.json"))["benchmarks"]:
            unit = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}[b["time_unit"]]
            add(b["name"], side, b["real_time"] * unit)
        text = open(f"{work}/bvp_{side}_{r}.txt").read()
        for key, label in (("setting up the BVP", "bvp: set-up"), ("flexinv dichotomy", "bvp: dichotomy"),
                           ("flexinv invert", "bvp: invert")):
            m = re.search(re.escape(key) + r"\s+([0-9.]+) ms", text)
            if m: add(label, side, float(m.group(1)) * 1e-3)
        t0, t1 = map(float, open(f"{work}/diag_{side}_{r}.txt").read().split())
        add("diagnose 20 s x 4 channels", side, t1 - t0)
def fmt(s):
    return f"{s * 1e9:9.1f} ns" if s < 1e-6 else f"{s * 1e6:9.2f} us" if s < 1e-3 else \
           f"{s * 1e3:9.3f} ms" if s < 1 else f"{s:9.3f} s "
print(f"{'benchmark (median of %d rounds)' % rounds:48s} {'reference':>13s} {'new':>13s}  new/ref")
for name, v in rows.items():
    if not v["ref"] or not v["new"]: continue
    a, b = statistics.median(v["ref"]), statistics.median(v["new"])
    print(f"{name:48s} {fmt(a):>13s} {fmt(b):>13s}  {b / a:6.3f}")
PY
