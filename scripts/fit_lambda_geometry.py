#!/usr/bin/python3
"""Geometry of the lambda robot's long link that reproduces seed 000's Table 1.

The paper gives no dimensions. Its ANSYS modal analysis of the long link locks two translations
at the first joint and one at the second: a beam pinned at x = 0, supported transversely at the
loop joint x_m, with the rigid bodies of that joint and of the end-effector attached. This script
solves that Euler-Bernoulli FE problem (cubic Hermite elements, the same as problems/beam_fe.cpp)
and fits the section and the attached masses to the six frequencies by least squares in log f.
Steel (E = 210 GPa, 7850 kg/m^3), a 1.0 m link with the joint at its middle: the fit chooses the
strip's width and thickness and the two bodies' masses and rotary inertias.

    /usr/bin/python3 scripts/fit_lambda_geometry.py          # prints the fitted parameters
"""
import numpy as np
from scipy.linalg import eigh
from scipy.optimize import least_squares

L, XM, NE = 1.0, 0.5, 40
E, RHO = 210e9, 7850.0
MODEL1 = np.array([2.49, 20.42, 37.48, 71.18, 110.7, 145.8])
MODEL2 = np.array([2.46, 20.30, 37.23, 70.81, 110.4, 145.5])


def hermite_row(x, nd, deriv=0):
    h = L / NE
    e = min(int(x / h), NE - 1)
    s = x / h - e
    if deriv == 0:
        N = [1 - 3 * s**2 + 2 * s**3, h * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3, h * (-s**2 + s**3)]
    else:
        N = [(-6 * s + 6 * s**2) / h, 1 - 4 * s + 3 * s**2, (6 * s - 6 * s**2) / h, -2 * s + 3 * s**2]
    row = np.zeros(nd)
    row[2 * e:2 * e + 4] = N
    return row


def frequencies(EI, rhoA, m_mid, J_mid, m_ee, J_ee, xm=XM, n=6, supported=True):
    h = L / NE
    nd = 2 * (NE + 1)
    K = np.zeros((nd, nd))
    M = np.zeros((nd, nd))
    ke = EI / h**3 * np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                               [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]])
    me = rhoA * h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                                    [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    for e in range(NE):
        d = slice(2 * e, 2 * e + 4)
        K[d, d] += ke
        M[d, d] += me
    t, r = hermite_row(xm, nd), hermite_row(xm, nd, 1)
    M += m_mid * np.outer(t, t) + J_mid * np.outer(r, r)
    M[2 * NE, 2 * NE] += m_ee
    M[2 * NE + 1, 2 * NE + 1] += J_ee
    G = np.zeros((2 if supported else 1, nd))
    G[0, 0] = 1
    if supported:
        G[1] = t
    Z = np.linalg.svd(G)[2][G.shape[0]:].T
    w = eigh(Z.T @ K @ Z, Z.T @ M @ Z, eigvals_only=True)
    w = np.sqrt(np.maximum(w, 0)) / (2 * np.pi)
    return w[w > 1e-6][:n]


B = 0.05  # strip width [m]: frequencies depend on mass ratios only, so one size is fixed


def unpack(x):
    t, m_mid, J_mid, m_ee, J_ee = np.exp(x[:5])
    xm = 0.3 + 0.4 / (1 + np.exp(-x[5]))
    return t, m_mid, J_mid, m_ee, J_ee, xm


def fit(target, x0):
    def res(x):
        t, m_mid, J_mid, m_ee, J_ee, xm = unpack(x)
        f = frequencies(E * B * t**3 / 12, RHO * B * t, m_mid, J_mid, m_ee, J_ee, xm)
        return np.log(f / target)
    lo = np.r_[np.log([5e-4, 1e-3, 1e-6, 1e-3, 1e-6]), -6]
    hi = np.r_[np.log([1e-2, 5.0, 0.1, 5.0, 0.1]), 6]
    r = least_squares(res, np.r_[np.log(x0[:5]), x0[5]], bounds=(lo, hi), xtol=1e-15, ftol=1e-15)
    return unpack(r.x), r


if __name__ == "__main__":
    best = None
    for x0 in ([0.003, 0.3, 1e-3, 0.5, 1e-3, 0.0], [0.004, 0.8, 1e-3, 0.3, 5e-3, 0.5],
               [0.002, 0.1, 1e-4, 1.0, 1e-2, -0.5], [0.005, 1.5, 5e-3, 0.8, 2e-3, 0.0],
               [0.003, 0.5, 1e-2, 0.2, 1e-4, 1.0], [0.002, 0.05, 1e-5, 0.1, 1e-5, 0.0]):
        x, r = fit(MODEL1, x0)
        if best is None or r.cost < best[1].cost:
            best = (x, r)
    x, r = best
    t, m_mid, J_mid, m_ee, J_ee, xm = x
    b = B
    f = frequencies(E * b * t**3 / 12, RHO * b * t, m_mid, J_mid, m_ee, J_ee, xm)
    print("joint at x_m = %.5g m" % xm)
    print("model-1: width %.5g m, thickness %.5g m, EI %.6g N m^2, rhoA %.6g kg/m" %
          (b, t, E * b * t**3 / 12, RHO * b * t))
    print("  joint body %.5g kg, %.5g kg m^2; end-effector %.5g kg, %.5g kg m^2" % (m_mid, J_mid, m_ee, J_ee))
    print("  f  =", np.round(f, 3))
    print("  Table 1:", MODEL1, " rel. diff:", np.round(f / MODEL1 - 1, 4))
    # model-2: the paper lowers the height (thickness) and the stiffness; same bodies.
    def res2(y):
        kE, kt = np.exp(y)
        t2 = t * kt
        f2 = frequencies(kE * E * b * t2**3 / 12, RHO * b * t2, m_mid, J_mid, m_ee, J_ee, xm)
        return np.log(f2 / MODEL2)
    r2 = least_squares(res2, [0.0, 0.0], xtol=1e-14, ftol=1e-14)
    kE, kt = np.exp(r2.x)
    t2 = t * kt
    f2 = frequencies(kE * E * b * t2**3 / 12, RHO * b * t2, m_mid, J_mid, m_ee, J_ee, xm)
    print("model-2: E x %.5f, thickness x %.5f -> thickness %.5g m, EI %.6g, rhoA %.6g" %
          (kE, kt, t2, kE * E * b * t2**3 / 12, RHO * b * t2))
    print("  f  =", np.round(f2, 3))
    print("  Table 1:", MODEL2, " rel. diff:", np.round(f2 / MODEL2 - 1, 4))
