#!/usr/bin/python3
"""Convert a KUKA KR300 recording (Weigand et al.) to a flexinv data CSV for axis 1 as one elastic
joint (examples/models/kuka_kr300_axis1.yaml).

Usage: scripts/data/kuka_axis1.py IN_CSV OUT_CSV [--keep-offset] [--rest 0.2]
       [--convention axis|motor]

IN_CSV  ../shared/data/kuka_kr300_weigand/csv/recorded_{A,B,C}.csv (250 Hz, t = 0 ... 10 s)
OUT_CSV columns (the names of the model file):
  t        [s]    time_s
  tau      [N m]  act_torque_abs_nm_ax1 * G, G = 1798/7 = 256.857 (gear ratio, PARAMETERS.md)
  q_motor  [rad]  act_pos_mot_deg_ax1 (motor encoder, already scaled to the axis side)
  q_link   [rad]  act_pos_se_deg_ax1 (secondary, link-side encoder) + encoder offset (below)

Torque side and units. act_torque_abs_nm is the measured MOTOR torque in N m on the motor side:
PROVENANCE.txt says so, and the repo's feed-forward (Robot_reference_dynamics.m) computes
tau_ff = (1/u) * (link-side torque) with u = G, in the same units as this column (both are about
±9 N m for axis 1, i.e. ±2300 N m at the link). The model uses the axis-side convention
(gear_ratio 1, motor inertia J_m G^2), so the torque is referred to the axis side by multiplying
with G, assuming a lossless gearbox (efficiency 1). The constant per-axis offset between
act_torque_abs and act_torque_rel (+0.387 N m for axis 1 of A) is kept (abs is what the repo fits).
With --convention motor the file is written for a model with gear_ratio G instead: tau is the raw
motor torque and q_motor = G * motor-encoder angle (motor side, rad).

Encoder offset. The two encoders disagree by a constant of about ±0.06..0.085 deg (1.0..1.5e-3 rad)
already at standstill (its sign differs between A/B and C). At the nominal gearbox stiffness
(4.5778e6 N m/rad) that would be a spring torque of about 5000..6500 N m, while the measured
standstill torque is about 500 N m: the offset is taken as an encoder-zero mismatch. By default
q_link is shifted so that the deflection q_motor - q_link over the first --rest seconds (robot at
rest; the motion starts at about 1.4 s) equals the standstill torque / nominal stiffness.
--keep-offset writes the secondary encoder unchanged.
"""
import argparse
import csv
import math
import sys

G = 1798.0 / 7.0          # axis-1 gear ratio (motor angle / link angle)
K_NOMINAL = 4.5778e6      # para.c_rad_ff(1), gearbox stiffness, link side [N m/rad]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inp")
    ap.add_argument("out")
    ap.add_argument("--keep-offset", action="store_true", help="do not correct the encoder offset")
    ap.add_argument("--rest", type=float, default=0.2, help="initial standstill span [s]")
    ap.add_argument("--convention", choices=["axis", "motor"], default="axis")
    a = ap.parse_args()

    with open(a.inp, newline="") as f:
        rows = list(csv.DictReader(f))
    cols = ["time_s", "act_torque_abs_nm_ax1", "act_pos_mot_deg_ax1", "act_pos_se_deg_ax1"]
    for c in cols:
        if c not in rows[0]:
            sys.exit(f"{a.inp}: missing column {c}")
    r = math.pi / 180.0
    t = [float(x["time_s"]) for x in rows]
    tau_m = [float(x["act_torque_abs_nm_ax1"]) for x in rows]
    qm = [float(x["act_pos_mot_deg_ax1"]) * r for x in rows]
    ql = [float(x["act_pos_se_deg_ax1"]) * r for x in rows]
    n = len(t)
    dt = (t[-1] - t[0]) / (n - 1)
    for i in range(1, n):
        if abs(t[i] - t[i - 1] - dt) > 1e-4 * dt:
            sys.exit(f"{a.inp}: row {i + 2}: not uniformly sampled")

    offset = 0.0
    if not a.keep_offset:
        n0 = max(1, int(round(a.rest / dt)))
        d0 = sum(qm[i] - ql[i] for i in range(n0)) / n0
        tau0 = G * sum(tau_m[:n0]) / n0
        offset = d0 - tau0 / K_NOMINAL   # added to q_link
        print(f"standstill (first {n0} samples): deflection {d0:.6g} rad, torque {tau0:.6g} N m "
              f"(axis side) -> q_link shifted by {offset:+.6g} rad ({offset / r:+.5f} deg)")

    with open(a.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "tau", "q_motor", "q_link"])
        for i in range(n):
            if a.convention == "axis":
                tau, qmo = G * tau_m[i], qm[i]
            else:
                tau, qmo = tau_m[i], G * qm[i]
            # time from the uniform grid (the input column carries float32 round-off)
            w.writerow([f"{i * dt:.6f}", f"{tau:.9g}", f"{qmo:.10g}", f"{ql[i] + offset:.10g}"])
    print(f"{a.out}: {n} rows, dt = {dt:.6g} s, convention {a.convention}")


if __name__ == "__main__":
    main()
