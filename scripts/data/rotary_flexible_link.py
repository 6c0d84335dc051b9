#!/usr/bin/python3
"""Convert the Quanser rotary-flexible-link recording to a flexinv data CSV.

Usage: scripts/data/rotary_flexible_link.py IN_CSV OUT_CSV [--L 0.419]

IN_CSV  ../shared/data/rotary_flexible_link/step_response_5s.csv
        columns time_s, theta_ref_deg, theta_meas_deg, alpha_defl_deg, Vm_V (500 Hz, t = 0.002 ... 5 s)
OUT_CSV columns (the names of examples/models/quanser_rotary_flexible_link.yaml):
        t          [s]   time, shifted so that the first sample is t = 0
        V          [V]   motor voltage Vm (model input)
        theta_hub  [rad] servo (hub) angle theta_meas  (sensor kind hub_angle)
        w_tip      [m]   tip deflection in the hub frame, L * alpha  (sensor kind tip_deflection)

Sign: alpha has the sign of flexinv's body-frame deflection w(L) (the data shows alpha < 0 while
the hub accelerates in +theta, i.e. the link lags), so no sign change is applied. The reference
theta_ref is dropped (the model does not use it). Uses only the standard library.
"""
import argparse
import csv
import math
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inp")
    ap.add_argument("out")
    ap.add_argument("--L", type=float, default=0.419, help="link length [m] (Quanser: 0.419)")
    a = ap.parse_args()

    with open(a.inp, newline="") as f:
        rows = list(csv.DictReader(f))
    need = ["time_s", "theta_meas_deg", "alpha_defl_deg", "Vm_V"]
    for k in need:
        if k not in rows[0]:
            sys.exit(f"{a.inp}: missing column {k}")
    t = [float(r["time_s"]) for r in rows]
    dt = (t[-1] - t[0]) / (len(t) - 1)
    for i in range(1, len(t)):
        if abs(t[i] - t[i - 1] - dt) > 1e-6 * dt + 1e-9:
            sys.exit(f"{a.inp}: row {i + 2}: not uniformly sampled (step {t[i] - t[i - 1]} vs {dt})")
    t0 = t[0]
    d2r = math.pi / 180.0
    with open(a.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "V", "theta_hub", "w_tip"])
        for i, r in enumerate(rows):
            # t from the uniform grid (avoids round-off in the 0.002-step input column)
            w.writerow([f"{i * dt:.6f}", f"{float(r['Vm_V']):.9g}",
                        f"{float(r['theta_meas_deg']) * d2r:.9g}",
                        f"{a.L * float(r['alpha_defl_deg']) * d2r:.9g}"])
    print(f"{a.out}: {len(rows)} rows, dt = {dt:.6g} s, t0 shifted by {-t0:+.6g} s")


if __name__ == "__main__":
    main()
