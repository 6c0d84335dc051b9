#!/usr/bin/python3
"""Link-side inertia about axis 1 of the KUKA KR300 R2500 ultra (200 kg payload), for
examples/models/kuka_kr300_axis1.yaml.

Usage: scripts/data/kuka_axis1_inertia.py [RECORDED_CSV ...]
       (default: ../shared/data/kuka_kr300_weigand/csv/recorded_{A,B,C}.csv)

Parameters: ../shared/data/kuka_kr300_weigand/PARAMETERS.md (the repo's Robotics-Toolbox model
model_KUKA_Quantec_Ultra_KR300.m): standard DH  T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i),
theta_i = q_i + offset_i, base = Rx(180 deg); COM r_i and inertia I_i (about the COM) in frame i.
Link 6 is the axis-6 mass plus the 200 kg payload lumped as one point mass (no inertia tensor given).

Configuration: the recorded positions start at 0 (the trajectory generator subtracts the start
pose); the repo's feed-forward code (create_traj_for_robot/Robot_reference_dynamics.m) evaluates
its model at q_global = q_recorded + qs with qs = [0, -90, 90, 0, 0, 0] deg. The same start pose is
used here. Axes 2..6 at their mean over the record (act_pos_mot_deg, motor encoder scaled to the axis
side; axis 1 itself does not change the inertia about its own axis).

    J_1 = sum_i  m_i |z0 x (c_i - o0)|^2 + z0' R_i I_i R_i' z0

with z0 the axis of joint 1 and c_i the COM of link i in the base frame. Prints the contribution
of each link, the total at the mean configuration of each file, and the range of J_1 over the
record (the one-axis model keeps J_1 constant).
"""
import csv
import math
import os
import sys

import numpy as np

D2R = math.pi / 180.0
# d, a, alpha, offset [rad], m, r [m], I (xx, yy, zz, xy, yz, xz) [kg m^2]
LINKS = [
    (-0.675, 0.350, math.pi / 2, 0.0, 395.40, (-0.353, 0.174, -0.004),
     (16733765, 29799119, 32814954, -1703664, 129384, 4404062)),
    (-0.189, 1.150, 0.0, 0.0, 339.12, (-0.709, -0.001, 0.023),
     (7507819, 88886691, 88673761, 430046, 173157, -4396607)),
    (0.189, 0.041, -math.pi / 2, 90 * D2R, 105.21, (-0.018, -0.018, -0.076),
     (10783798, 10186135, 1943179, 118474, -606384, -101950)),
    (-1.000, 0.0, math.pi / 2, 0.0, 35.80, (0.0, 0.236, 0.001),
     (425035, 217993, 428465, -4, -11353, -27)),
    (0.0, 0.0, -math.pi / 2, 0.0, 31.46, (0.0, -0.080, -0.009),
     (283826, 229562, 258266, -4, -19521, -120)),
]
M_PAY = 200.0 + 17.78                                   # payload + axis-6 mass, lumped
R_PAY = (200.0 * 0.100 + 17.78 * (-0.050)) / M_PAY      # COM on z6 [m]
LINKS.append((-0.240, 0.0, math.pi, 0.0, M_PAY, (0.0, 0.0, R_PAY), (0, 0, 0, 0, 0, 0)))
QS = np.array([0, -90, 90, 0, 0, 0]) * D2R              # start pose of the recordings (repo)
NAMES = ["link 1 (carousel)", "link 2", "link 3", "link 4", "link 5", "link 6 + payload"]


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def dh(theta, d, a, alpha):
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0, sa, ca, d], [0, 0, 0, 1.0]])


def inertia_about_axis1(q):
    """Per-link contributions to the inertia about joint axis 1 at joint angles q [rad]."""
    T = rx(math.pi)                      # base
    z0, o0 = T[:3, 2].copy(), T[:3, 3].copy()
    parts = []
    for qi, (d, a, alpha, off, m, r, Iv) in zip(q, LINKS):
        T = T @ dh(qi + off, d, a, alpha)
        R, p = T[:3, :3], T[:3, 3]
        c = p + R @ np.array(r)
        xx, yy, zz, xy, yz, xz = (v * 1e-6 for v in Iv)
        I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        rho = np.cross(z0, c - o0)
        parts.append(m * rho @ rho + z0 @ R @ I @ R.T @ z0)
    return np.array(parts)


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return np.array([[float(r[f"act_pos_mot_deg_ax{k}"]) for k in range(1, 7)] for r in rows]) * D2R


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    files = sys.argv[1:] or [os.path.join(here, "../../../shared/data/kuka_kr300_weigand/csv",
                                          f"recorded_{x}.csv") for x in "ABC"]
    print("start pose qs [deg]:", (QS / D2R).round(1).tolist())
    print("at the start pose (recorded q = 0):",
          f"J_1 = {inertia_about_axis1(QS).sum():.1f} kg m^2")
    for path in files:
        q = read(path) + QS
        qm = q.mean(axis=0)
        parts = inertia_about_axis1(qm)
        series = np.array([inertia_about_axis1(qk).sum() for qk in q[::5]])
        print(f"\n{os.path.basename(path)}: mean configuration axes 1..6 [deg] =",
              (qm / D2R).round(2).tolist())
        for n, p in zip(NAMES, parts):
            print(f"  {n:18s} {p:10.1f} kg m^2")
        print(f"  links 2..6 + payload {parts[1:].sum():8.1f} kg m^2")
        print(f"  total (links 1..6)   {parts.sum():8.1f} kg m^2   <- link-side J about axis 1")
        print(f"  over the record: J_1 from {series.min():.1f} to {series.max():.1f} kg m^2 "
              f"(mean {series.mean():.1f})")


if __name__ == "__main__":
    main()
