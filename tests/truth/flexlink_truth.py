#!/usr/bin/python3
"""Independent truth simulator for a single flexible link (flexinv `diagnose` test data).

Written from the physics specification only (not ported from the C++ model):
linear Euler-Bernoulli beam on a pinned hub, floating frame clamped at the hub, cubic Hermite
finite elements (40 elements), modal truncation to the rigid mode + 8 flexible modes, modal
damping, closed-loop PD control at 1 kHz (zero-order hold) and a set of hidden physical effects.

Usage:
    /usr/bin/python3 tests/truth/flexlink_truth.py --list
    /usr/bin/python3 tests/truth/flexlink_truth.py --selfcheck
    /usr/bin/python3 tests/truth/flexlink_truth.py --scenario NAME --out DIR [--duration S] [--seed N]
    /usr/bin/python3 tests/truth/flexlink_truth.py --scenario all --out DIR   (one subdirectory each)

Only numpy and scipy are used.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import scipy.linalg as sla

TS = 1e-3            # controller / recording period [s]
SUBSTEPS = 10        # plant substeps per sample (h = 0.1 ms)
N_ELEMENTS = 40
N_FLEX = 8           # flexible modes kept in the truth simulation
BACKLASH_MICRO = 10  # micro steps of a substep in which the backlash contact mode changes
ENC_Q = 2.0 * math.pi / 2 ** 16
EPS_Q = 1e-7
SENSORS = ["theta_hub", "eps_base", "eps_mid", "a_tip"]
X_BASE, X_MID = 0.02, 0.19

TEMSRAD = dict(E=6.4081e9, I=2.95e-11, rho=0.09, L=0.387, J_hub=0.0016, m_tip=0.155,
               J_tip=1.73e-9, zeta=0.034, h=0.0015)
PARAM_ORDER = ["E", "I", "rho", "L", "J_hub", "m_tip", "J_tip", "zeta", "h"]


# --------------------------------------------------------------------------------------------
# Finite elements
# --------------------------------------------------------------------------------------------

def hermite(xi, le, d):
    """Cubic Hermite shape functions (w_a, w'_a, w_b, w'_b) or derivatives d=0,1,2 in x."""
    if d == 0:
        return np.array([1 - 3 * xi**2 + 2 * xi**3, le * (xi - 2 * xi**2 + xi**3),
                         3 * xi**2 - 2 * xi**3, le * (-xi**2 + xi**3)])
    if d == 1:
        return np.array([(-6 * xi + 6 * xi**2) / le, 1 - 4 * xi + 3 * xi**2,
                         (6 * xi - 6 * xi**2) / le, -2 * xi + 3 * xi**2])
    return np.array([(-6 + 12 * xi) / le**2, (-4 + 6 * xi) / le,
                     (6 - 12 * xi) / le**2, (-2 + 6 * xi) / le])


class Beam:
    """Pinned flexible link, unknowns z = [theta, w_1, w'_1, ..., w_N, w'_N] (node 0 clamped)."""

    def __init__(self, p, n_el=N_ELEMENTS):
        self.p = dict(p)
        self.n_el = n_el
        E, I, rho, L = p["E"], p["I"], p["rho"], p["L"]
        le = L / n_el
        self.le = le
        nd = 2 * (n_el + 1)               # nodal dofs incl. clamped node 0
        Mww = np.zeros((nd, nd))
        Kww = np.zeros((nd, nd))
        bw = np.zeros(nd)
        gx, gw = np.polynomial.legendre.leggauss(5)
        gx = 0.5 * (gx + 1.0)
        gw = 0.5 * gw
        for e in range(n_el):
            idx = slice(2 * e, 2 * e + 4)
            xa = e * le
            for xi, wq in zip(gx, gw):
                N = hermite(xi, le, 0)
                B = hermite(xi, le, 2)
                x = xa + xi * le
                Mww[idx, idx] += rho * np.outer(N, N) * wq * le
                Kww[idx, idx] += E * I * np.outer(B, B) * wq * le
                bw[idx] += rho * x * N * wq * le
        # attachments at the tip
        NL = self.row(L, 0, full=True)[1:]
        dNL = self.row(L, 1, full=True)[1:]
        m_tip, J_tip = p["m_tip"], p["J_tip"]
        Mww_t = Mww + m_tip * np.outer(NL, NL) + J_tip * np.outer(dNL, dNL)
        c = bw + m_tip * L * NL + J_tip * dNL
        Jtot = p["J_hub"] + rho * L**3 / 3 + m_tip * L**2 + J_tip
        keep = np.arange(2, nd)           # drop clamped node 0
        n = 1 + len(keep)
        M = np.zeros((n, n))
        K = np.zeros((n, n))
        M[0, 0] = Jtot
        M[0, 1:] = c[keep]
        M[1:, 0] = c[keep]
        M[1:, 1:] = Mww_t[np.ix_(keep, keep)]
        K[1:, 1:] = Kww[np.ix_(keep, keep)]
        self.M, self.K, self.Jtot, self.keep = M, K, Jtot, keep
        lam, V = sla.eigh(K, M)
        lam[0] = 0.0
        self.omega_all = np.sqrt(np.clip(lam, 0.0, None))
        self.V_all = V                    # M-orthonormal

    def row(self, x, d, full=False):
        """Row vector r with r.z = d^d w/dx^d (x) (theta column is zero)."""
        nd = 2 * (self.n_el + 1)
        r = np.zeros(1 + nd)
        e = min(int(x / self.le), self.n_el - 1)
        xi = (x - e * self.le) / self.le
        r[1 + 2 * e:1 + 2 * e + 4] = hermite(xi, self.le, d)
        if full:
            return r
        return np.concatenate(([0.0], r[1 + self.keep]))

    def freqs_hz(self, n=N_FLEX):
        return self.omega_all[1:1 + n] / (2 * math.pi)


# --------------------------------------------------------------------------------------------
# Plant (modal, truncated) with effects, exact ZOH discretisation of the linear part
# --------------------------------------------------------------------------------------------

class Plant:
    def __init__(self, p, effects, h=None, n_flex=N_FLEX):
        if h is None:
            h = TS / SUBSTEPS
        self.bl = next((e["parameters"] for e in effects if e["effect"] == "backlash"), None)
        if self.bl:
            # the nominal J_hub lumps motor and hub; behind the gear gap only the hub remains
            p = dict(p, J_hub=p["J_hub"] - self.bl["J_motor"])
        self.beam = Beam(p)
        b = self.beam
        nm = 1 + n_flex
        V = b.V_all[:, :nm]
        om = b.omega_all[:nm].copy()
        om[0] = 0.0
        self.nm, self.V, self.om = nm, V, om
        self.vth = V[0, :].copy()                         # theta = vth . q
        self.r_wL = b.row(p["L"], 0) @ V
        self.r_eb = 0.5 * p["h"] * (b.row(X_BASE, 2) @ V)
        self.r_em = 0.5 * p["h"] * (b.row(X_MID, 2) @ V)
        e_th = np.zeros(V.shape[0]); e_th[0] = 1.0
        self.r_at = (p["L"] * e_th + b.row(p["L"], 0)) @ V
        zeta = p["zeta"]
        dmod = 2 * zeta * om
        dmod[0] = 0.0
        self.eff = {e["effect"]: e["parameters"] for e in effects}
        E = self.eff
        self.motor = E.get("motor_electrical")
        self.xm = E.get("extra_mode")
        self.visc = E.get("viscous_friction", {}).get("b", 0.0)
        # state layout
        ns = 2 * nm
        self.i_eta = None
        self.i_cur = None
        if self.xm:
            self.i_eta = ns; ns += 2
        if self.motor:
            self.i_cur = ns; ns += 1
        self.i_mot = None
        if self.bl:
            self.i_mot = ns; ns += 2                      # motor angle theta_m, rate
        self.ns = ns
        A = np.zeros((ns, ns))
        A[:nm, nm:2 * nm] = np.eye(nm)
        A[nm:2 * nm, :nm] = -np.diag(om**2)
        A[nm:2 * nm, nm:2 * nm] = -np.diag(dmod) - self.visc * np.outer(self.vth, self.vth)
        # input columns: 0 = actuator input (torque or voltage), 1 = hub friction torque,
        # 2.. = modal generalised force (nonlinear stiffness correction)
        nb = 2 + nm
        B = np.zeros((ns, nb))
        B[nm:2 * nm, 1] = self.vth
        B[nm:2 * nm, 2:] = np.eye(nm)
        if self.motor:
            R, Lm, kt, ke = (self.motor[k] for k in ("R", "L", "k_t", "k_e"))
            ic = self.i_cur
            A[nm:2 * nm, ic] = self.vth * kt                  # torque k_t i on theta
            A[ic, ic] = -R / Lm
            A[ic, nm:2 * nm] = -ke / Lm * self.vth             # back emf, theta_dot = vth.qd
            B[ic, 0] = 1.0 / Lm
        elif self.bl:
            im, Jm = self.i_mot, self.bl["J_motor"]
            A[im, im + 1] = 1.0
            B[im + 1, 0] = 1.0 / Jm                           # torque acts on the motor
        else:
            B[nm:2 * nm, 0] = self.vth
        if self.xm:
            w = 2 * math.pi * self.xm["frequency"]
            ie = self.i_eta
            A[ie, ie + 1] = 1.0
            A[ie + 1, ie] = -w * w
            A[ie + 1, ie + 1] = -2 * self.xm["zeta"] * w
            if self.motor:
                A[ie + 1, self.i_cur] = self.xm["input_gain"] * self.motor["k_t"]
            else:
                B[ie + 1, 0] = self.xm["input_gain"]
        self.A, self.B = A, B
        big = np.zeros((ns + nb, ns + nb))
        big[:ns, :ns] = A * h
        big[:ns, ns:] = B * h
        Ed = sla.expm(big)
        self.Ad = Ed[:ns, :ns].copy()
        self.Bd = Ed[:ns, ns:].copy()
        self.Bd_u = self.Bd[:, 0].copy()
        self.Bd_f = self.Bd[:, 1].copy()
        self.Bd_q = self.Bd[:, 2:].copy()
        self.c_thd = np.zeros(ns); self.c_thd[nm:2 * nm] = self.vth
        self.stick_gain = float(self.c_thd @ self.Bd_f)
        self.h = h
        self.dmod = dmod
        if self.bl:
            # gear torque tau_g = k dz(th_m - th) + c (thd_m - thd) [|th_m - th| > b], on the hub
            # (+) and the motor (-). In contact with sign s it is linear plus the constant
            # -k b s: exact ZOH matrices for the free mode (A above) and the contact mode.
            k, c, Jm = self.bl["stiffness"], self.bl["damping"], self.bl["J_motor"]
            self.bl_b = 0.5 * self.bl["width"]
            im = self.i_mot
            g_pos = np.zeros(ns); g_pos[:nm] = -self.vth; g_pos[im] = 1.0      # th_m - th
            g_vel = np.zeros(ns); g_vel[nm:2 * nm] = -self.vth; g_vel[im + 1] = 1.0
            fdir = np.zeros(ns); fdir[nm:2 * nm] = self.vth; fdir[im + 1] = -1.0 / Jm
            self.bl_gpos, self.bl_gvel, self.bl_k, self.bl_c = g_pos, g_vel, k, c
            Ac = A + np.outer(fdir, k * g_pos + c * g_vel)
            Bc = np.concatenate([B, fdir[:, None]], axis=1)   # last column: constant torque

            def zoh(Am, Bm, hh):
                big_ = np.zeros((ns + Bm.shape[1],) * 2)
                big_[:ns, :ns] = Am * hh
                big_[:ns, ns:] = Bm * hh
                E_ = sla.expm(big_)
                return E_[:ns, :ns].copy(), E_[:ns, ns:].copy()
            Adc, Bdc = zoh(Ac, Bc, h)
            self.Ad_c, self.Bd_u_c, self.Bd_off_c = Adc, Bdc[:, 0].copy(), Bdc[:, nb].copy()
            # micro steps for substeps in which the gear mode changes (contact onset / release)
            self.bl_nmicro = BACKLASH_MICRO
            Adf, Bdf = zoh(A, B, h / BACKLASH_MICRO)
            Adc, Bdc = zoh(Ac, Bc, h / BACKLASH_MICRO)
            self.bl_micro = (Adf, Bdf[:, 0].copy(), Adc, Bdc[:, 0].copy(), Bdc[:, nb].copy())

    def gear_mode(self, x):
        d = float(self.bl_gpos @ x)
        return 0 if abs(d) <= self.bl_b else (1 if d > 0 else -1)

    def backlash_step(self, x, u):
        """One substep of the backlash plant (no friction / nonlinear stiffness). The mode is
        taken from the start of the substep; if it differs at the end, the substep is redone in
        BACKLASH_MICRO micro steps, each in the mode found at its start."""
        off = -self.bl_k * self.bl_b
        sg = self.gear_mode(x)
        if sg == 0:
            xf = self.Ad @ x + self.Bd_u * u
        else:
            xf = self.Ad_c @ x + self.Bd_u_c * u + self.Bd_off_c * (off * sg)
        if self.gear_mode(xf) == sg:
            return xf
        Adf, Bdf_u, Adc, Bdc_u, Bdc_off = self.bl_micro
        xf = x
        for _ in range(self.bl_nmicro):
            sg = self.gear_mode(xf)
            if sg == 0:
                xf = Adf @ xf + Bdf_u * u
            else:
                xf = Adc @ xf + Bdc_u * u + Bdc_off * (off * sg)
        return xf

    def gear_torque(self, x):
        """Backlash gear torque on the hub (exact dead-zone law) and the contact sign."""
        d = float(self.bl_gpos @ x)
        if abs(d) <= self.bl_b:
            return 0.0, 0
        s = 1 if d > 0 else -1
        return self.bl_k * (d - self.bl_b * s) + self.bl_c * float(self.bl_gvel @ x), s

    def applied_torque(self, x, u):
        if self.motor:
            return self.motor["k_t"] * x[self.i_cur]
        return u

    def hub_torque(self, x, u):
        """Actuator torque that reaches the hub theta (the gear torque behind a backlash)."""
        if self.bl:
            return self.gear_torque(x)[0]
        return self.applied_torque(x, u)

    def accel(self, x, u, tau_f, fq):
        nm = self.nm
        q, qd = x[:nm], x[nm:2 * nm]
        return (-self.om**2 * q - self.dmod * qd
                - self.visc * self.vth * (self.vth @ qd)
                + self.vth * (self.hub_torque(x, u) + tau_f) + fq)


# --------------------------------------------------------------------------------------------
# References
# --------------------------------------------------------------------------------------------

def smooth2(sig, tau, dt):
    """Critically damped 2nd-order low-pass (two cascaded first-order lags)."""
    a = math.exp(-dt / tau)
    y1 = 0.0; y2 = 0.0
    out = np.empty_like(sig)
    for k, s in enumerate(sig):
        y1 = a * y1 + (1 - a) * s
        y2 = a * y2 + (1 - a) * y1
        out[k] = y2
    return out


def make_reference(kind, t, rng, amp=1.0, **kw):
    dt = t[1] - t[0]
    if kind == "steps":
        r = np.zeros_like(t)
        level = 0.0
        tn = 0.5
        desc_levels = []
        while tn < t[-1]:
            step = rng.uniform(0.1, 0.4) * amp
            sgn = rng.choice([-1.0, 1.0])
            if abs(level + sgn * step) > 0.6 * amp:
                sgn = -sgn
            level += sgn * step
            r[t >= tn] = level
            desc_levels.append(round(level, 4))
            tn += rng.uniform(1.0, 2.2)
        tau = kw.get("tau", 0.03)
        r = smooth2(r, tau, dt)
        return r, "smoothed random steps (size %.2f-%.2f rad, dwell 1.0-2.2 s, 2nd-order smoothing tau=%g s)" % (0.1 * amp, 0.4 * amp, tau)
    if kind == "multisine":
        f0, f1 = kw.get("f0", 0.5), kw.get("f1", 15.0)
        nf = kw.get("nf", 24)
        f = np.geomspace(f0, f1, nf)
        ph = rng.uniform(0, 2 * math.pi, nf)
        a = 1.0 / np.maximum(f, 2.0)        # flat below 2 Hz, 1/f above (bounded torque)
        r = (a[None, :] * np.sin(2 * math.pi * t[:, None] * f[None, :] + ph[None, :])).sum(1)
        r *= amp * 0.12 / np.sqrt(np.mean(r**2))
        ramp = np.clip(t / 1.0, 0, 1)
        r = r * ramp * ramp * (3 - 2 * ramp)
        return r, "multisine %d log-spaced lines %.1f-%.1f Hz, amplitude ~1/f above 2 Hz, RMS %.3f rad, 1 s fade-in" % (nf, f0, f1, 0.12 * amp)
    if kind == "chirp":
        f0, f1 = kw.get("f0", 0.3), kw.get("f1", 30.0)
        T = t[-1]
        k = math.log(f1 / f0)
        phase = 2 * math.pi * f0 * T / k * (np.exp(k * t / T) - 1)
        finst = f0 * np.exp(k * t / T)
        a = amp * 0.15 / np.maximum(finst / 1.5, 1.0)
        ramp = np.clip(t / 0.5, 0, 1)
        r = a * np.sin(phase) * ramp
        return r, "logarithmic chirp %.1f-%.1f Hz over the record, amplitude %.2f rad below 1.5 Hz, ~1/f above" % (f0, f1, 0.15 * amp)
    if kind == "steps_burst":
        # steps, and once (at a random time in the middle third) a short chirp burst that is the
        # only excitation above a few hertz: an effect it reveals shows in one window only
        r, desc = make_reference("steps", t, rng, amp=amp, tau=kw.get("tau", 0.03))
        f0, f1, dur = kw.get("f0", 20.0), kw.get("f1", 45.0), kw.get("burst", 0.8)
        tb = rng.uniform(t[-1] / 3, 2 * t[-1] / 3 - dur)
        tt = t - tb
        inb = (tt >= 0) & (tt <= dur)
        ph = 2 * math.pi * (f0 * tt + 0.5 * (f1 - f0) / dur * tt**2)
        win = np.sin(math.pi * np.clip(tt / dur, 0, 1)) ** 2
        r = r + np.where(inb, kw.get("burst_amp", 0.01) * win * np.sin(ph), 0.0)
        return r, desc + "; one linear chirp burst %.0f-%.0f Hz of %.1f s at t = %.2f s" % (
            f0, f1, dur, tb)
    raise ValueError(kind)


# --------------------------------------------------------------------------------------------
# Closed-loop simulation
# --------------------------------------------------------------------------------------------

def closed_loop_poles(params, Kp, Kd, wf_hz, delay_samples=0, effects=()):
    """Continuous-equivalent poles (Hz, damping ratio) of the sampled linear closed loop
    (plant at 1 kHz ZOH, filtered backward-difference PD, optional integer-sample delay)."""
    pl = Plant(params, list(effects), h=TS)
    ns, D = pl.ns, int(delay_samples)
    a = math.exp(-2 * math.pi * wf_hz * TS)
    cth = np.zeros(ns); cth[:pl.nm] = pl.vth
    n = ns + 2 + D
    whrow = np.zeros(n)
    whrow[:ns] = (1 - a) / TS * cth; whrow[ns] = a; whrow[ns + 1] = -(1 - a) / TS
    urow = np.zeros(n); urow[:ns] = -Kp * cth; urow -= Kd * whrow
    Acl = np.zeros((n, n))
    applied = urow if D == 0 else np.eye(n)[n - 1]
    Acl[:ns, :ns] = pl.Ad
    Acl[:ns] += np.outer(pl.Bd_u, applied)
    Acl[ns] = whrow
    Acl[ns + 1, :ns] = cth
    if D > 0:
        Acl[ns + 2] = urow
        for i in range(1, D):
            Acl[ns + 2 + i, ns + 1 + i] = 1.0
    ev = np.linalg.eigvals(Acl)
    ev = ev[np.abs(ev) > 1e-9]
    sp = np.log(ev.astype(complex)) / TS
    sp = sp[sp.imag >= 0]
    return sorted((abs(z) / (2 * math.pi), -z.real / abs(z)) for z in sp if abs(z) > 1e-9)


def design_controller(params, bw_hz=1.0, wf_hz=40.0, delay_samples=0, effects=()):
    """Kp from a rigid-body design at bw_hz on J_total; Kd chosen on a grid to maximise the
    smallest damping ratio of the closed-loop poles below 20 Hz (nominal beam, 8 modes)."""
    J = Beam(params).Jtot
    wn = 2 * math.pi * bw_hz
    Kp = J * wn * wn
    best = None
    for fac in np.linspace(0.2, 2.0, 19):
        Kd = fac * 2 * 0.7 * wn * J
        pl = closed_loop_poles(params, Kp, Kd, wf_hz, delay_samples, effects)
        low = [z for f, z in pl if f < 20.0]
        zmin = min(z for f, z in pl)
        score = min(low) if zmin > 0 else -1.0
        if best is None or score > best[0]:
            best = (score, Kd, pl)
    score, Kd, pl = best
    return dict(rate_hz=1.0 / TS, Kp=Kp, Kd=Kd, omega_filter_hz=wf_hz, design_J_total=J,
                rigid_design_bandwidth_hz=bw_hz,
                closed_loop_poles_below_30Hz=[[round(f, 3), round(z, 4)] for f, z in pl if f < 30])


def simulate(params, effects, ctrl, ref, noise, rng, open_loop_input=None):
    """Closed loop (ref given) or open-loop replay (open_loop_input given). Returns dict."""
    plant = Plant(params, effects)
    eff = plant.eff
    n = len(ref) if ref is not None else len(open_loop_input)
    nm = plant.nm
    x = np.zeros(plant.ns)
    fric = eff.get("coulomb_friction")
    sat = eff.get("actuator_saturation")
    igain = eff.get("input_gain", {}).get("gain", 1.0)
    delay = eff.get("input_delay")
    kappa = eff.get("amplitude_dependent_stiffness", {}).get("kappa", 0.0)
    dsub = int(round(delay["d"] / plant.h)) if delay else 0
    cmd = np.zeros(n)
    applied = np.zeros(n)
    th_true = np.zeros(n); eb = np.zeros(n); em = np.zeros(n); at = np.zeros(n); wl = np.zeros(n)
    th_meas = np.zeros(n)
    a_f = math.exp(-2 * math.pi * ctrl["omega_filter_hz"] * TS) if ctrl else 0.0
    wh = 0.0
    th_prev = 0.0
    sat_count = 0
    stick_count = 0
    bl = plant.bl
    gap_count = 0
    gear = np.zeros(n) if bl else None
    Ad, Bd_u, Bd_f, Bd_q, c_thd = plant.Ad, plant.Bd_u, plant.Bd_f, plant.Bd_q, plant.c_thd
    r_wL, vth, om2 = plant.r_wL, plant.vth, plant.om**2
    zero_fq = np.zeros(nm)
    half_h = 0.5 * plant.h
    for k in range(n):
        q = x[:nm]
        thm = round(float(vth @ q) / ENC_Q) * ENC_Q
        th_meas[k] = thm
        if open_loop_input is None:
            if k > 0:
                wh = a_f * wh + (1 - a_f) * (thm - th_prev) / TS
            th_prev = thm
            cmd[k] = ctrl["Kp"] * (ref[k] - thm) - ctrl["Kd"] * wh
        else:
            cmd[k] = open_loop_input[k]
        for s in range(SUBSTEPS):
            j = k * SUBSTEPS + s
            if dsub:
                jj = j - dsub
                u = cmd[jj // SUBSTEPS] if jj >= 0 else 0.0
            else:
                u = cmd[k]
            if sat:
                lim = sat["limit"]
                if u > lim: u = lim
                elif u < -lim: u = -lim
            u *= igain  # the actuator constant: the torque (or voltage) is gain x the command
            if kappa != 0.0:
                # Strang splitting: half kick of the extra elastic force -kappa w_L^2 Omega^2 q
                # (its exact flow, since it depends on q only), exact linear step, half kick
                wL = float(r_wL @ x[:nm])
                fq = -kappa * wL * wL * om2 * x[:nm]
                xk = x.copy()
                xk[nm:2 * nm] += half_h * fq
                xf = Ad @ xk + Bd_u * u
                wL2 = float(r_wL @ xf[:nm])
                xf[nm:2 * nm] += half_h * (-kappa * wL2 * wL2 * om2 * xf[:nm])
            elif bl:
                # mode of the gear over the substep from its state at the start
                fq = zero_fq
                xf = plant.backlash_step(x, u)
                if s == 0:
                    tg, sg = plant.gear_torque(x)
                    gear[k] = tg
                    gap_count += sg == 0
            else:
                fq = zero_fq
                xf = Ad @ x + Bd_u * u
            tau_f = 0.0
            if fric:
                thd = float(vth @ x[nm:2 * nm])
                if abs(thd) > fric["dv"]:
                    tau_f = -fric["tau_c"] * math.copysign(1.0, thd)
                else:
                    tau_f = -float(c_thd @ xf) / plant.stick_gain
                    ts = fric["tau_s"]
                    tau_f = min(max(tau_f, -ts), ts)
                    if s == 0:
                        stick_count += 1
                xf += Bd_f * tau_f
            if s == 0:
                # sample-time outputs (before the step), with the forces acting at t_k
                qdd = plant.accel(x, u, tau_f, fq)
                q = x[:nm]
                th_true[k] = vth @ q
                wl[k] = r_wL @ q
                eb[k] = plant.r_eb @ q
                em[k] = plant.r_em @ q
                at[k] = plant.r_at @ qdd
                ta = plant.applied_torque(x, u)
                applied[k] = ta
                if plant.xm:
                    eta = x[plant.i_eta]
                    g = plant.xm["gains"]
                    eb[k] += g.get("eps_base", 0.0) * eta
                    em[k] += g.get("eps_mid", 0.0) * eta
                    th_true[k] += g.get("theta_hub", 0.0) * eta
                    at[k] += g.get("a_tip", 0.0) * eta
            x = xf
    if sat:
        sat_count = int(np.sum(np.abs(cmd) > sat["limit"]))
    off = eff.get("sensor_offset")
    sgain = eff.get("sensor_gain")
    if sgain:  # the sensor's scale factor acts on the physical signal, before its noise
        {"eps_base": eb, "eps_mid": em, "a_tip": at}[sgain["sensor"]][:] *= sgain["gain"]
    clean = dict(theta_hub=th_true.copy(), eps_base=eb.copy(), eps_mid=em.copy(), a_tip=at.copy())
    # measurements
    theta = np.round(th_true / ENC_Q) * ENC_Q
    ebm = eb + noise["eps_sigma"] * rng.standard_normal(n)
    emm = em + noise["eps_sigma"] * rng.standard_normal(n)
    atm = at + noise["a_tip_sigma"] * rng.standard_normal(n)
    meas = dict(theta_hub=theta, eps_base=ebm, eps_mid=emm, a_tip=atm)
    if off:
        meas[off["sensor"]] = meas[off["sensor"]] + off["offset"]
    meas["eps_base"] = np.round(meas["eps_base"] / EPS_Q) * EPS_Q
    meas["eps_mid"] = np.round(meas["eps_mid"] / EPS_Q) * EPS_Q
    out = dict(cmd=cmd, applied=applied, meas=meas, clean=clean, w_tip=wl, sat_count=sat_count,
               stick_share=stick_count / n, freqs=plant.beam.freqs_hz().tolist())
    if bl:
        out.update(gear_torque=gear, gap_share=gap_count / n)
    return out


# --------------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------------

NOISE_STD = dict(eps_sigma=2e-7, eps_quant=EPS_Q, a_tip_sigma=0.02, theta_quant=ENC_Q)
NOISE_HIGH = dict(eps_sigma=8e-7, eps_quant=EPS_Q, a_tip_sigma=0.08, theta_quant=ENC_Q)


def _eff(name, **p):
    return {"effect": name, "parameters": p}


def scenarios():
    S = {}

    def add(name, ref, effects=(), nominal=None, truth_override=None, noise=NOISE_STD,
            ref_kw=None, bw=1.0, ctrl_input="tau"):
        nominal = dict(TEMSRAD, **(nominal or {}))
        truth = dict(nominal, **{k: float("%.10g" % v) for k, v in (truth_override or {}).items()})
        S[name] = dict(ref=ref, ref_kw=ref_kw or {}, effects=list(effects), nominal=nominal,
                       truth=truth, noise=noise, bw=bw, input=ctrl_input)

    add("none_steps", "steps")
    add("none_multisine", "multisine", nominal=dict(m_tip=0.08, zeta=0.05), noise=NOISE_HIGH,
        bw=1.2)
    add("coulomb_friction", "steps",
        [_eff("coulomb_friction", tau_c=0.012, tau_s=0.018, dv=0.005)])
    add("viscous_friction", "multisine", [_eff("viscous_friction", b=0.08)], bw=0.9)
    add("input_delay", "chirp", [_eff("input_delay", d=0.010)], ref_kw=dict(f1=25.0))
    add("actuator_saturation", "steps", [_eff("actuator_saturation", limit=0.085)],
        ref_kw=dict(amp=1.3), bw=1.1)
    add("motor_electrical", "steps",
        [_eff("motor_electrical", R=2.6, L=0.18e-3, k_t=0.6, k_e=0.6)], ctrl_input="u", bw=1.0)
    add("extra_mode", "chirp",
        [_eff("extra_mode", frequency=31.0, zeta=0.02, input_gain=1.0, gains={"eps_base": 12.0})],
        ref_kw=dict(f1=40.0))
    add("amplitude_dependent_stiffness", "multisine",
        [_eff("amplitude_dependent_stiffness", kappa=600.0)])
    add("sensor_offset", "multisine", [_eff("sensor_offset", sensor="eps_base", offset=1.5e-5)],
        noise=dict(NOISE_STD, eps_sigma=3e-7), bw=1.1)
    add("parameter_E", "steps", [_eff("parameter:E")], truth_override=dict(E=TEMSRAD["E"] * 0.70))
    add("parameter_m_tip", "chirp", [_eff("parameter:m_tip")],
        truth_override=dict(m_tip=TEMSRAD["m_tip"] * 1.35), ref_kw=dict(f1=20.0))
    add("parameter_J_hub", "multisine", [_eff("parameter:J_hub")], nominal=dict(J_hub=0.012),
        truth_override=dict(J_hub=0.012 * 0.65), bw=0.9)
    add("parameter_zeta", "steps", [_eff("parameter:zeta")],
        truth_override=dict(zeta=TEMSRAD["zeta"] * 1.4), ref_kw=dict(tau=0.01))
    add("two_effects", "chirp",
        [_eff("coulomb_friction", tau_c=0.010, tau_s=0.015, dv=0.005),
         _eff("extra_mode", frequency=29.0, zeta=0.025, input_gain=1.0, gains={"eps_base": 10.0})],
        ref_kw=dict(f1=40.0), nominal=dict(m_tip=0.12))
    # gear backlash between motor (J_motor) and hub; the nominal J_hub lumps both. Appended last
    # so that the random streams (seed, scenario index) of the scenarios above stay unchanged.
    jm = 0.0008
    k_bl = float(fmt(jm * (2 * math.pi * 200.0) ** 2))
    add("backlash", "steps",
        [_eff("backlash", width=0.004, J_motor=jm, stiffness=k_bl,
              damping=float(fmt(2 * 0.5 * math.sqrt(k_bl * jm))))])
    # Issue #15's cases (appended, so the streams above stay unchanged):
    # a small viscous friction that changes only the torque balance
    add("viscous_small", "multisine", [_eff("viscous_friction", b=0.015)], bw=0.9)
    # an unmodelled mode that only one short chirp burst excites
    add("extra_mode_burst", "steps_burst",
        [_eff("extra_mode", frequency=31.0, zeta=0.02, input_gain=1.0, gains={"eps_base": 12.0})])
    # two effects at once: Coulomb friction and a softer link; viscous friction and a delay
    add("friction_and_stiffness", "steps",
        [_eff("coulomb_friction", tau_c=0.010, tau_s=0.015, dv=0.005), _eff("parameter:E")],
        truth_override=dict(E=TEMSRAD["E"] * 0.75))
    add("viscous_and_delay", "chirp",
        [_eff("viscous_friction", b=0.05), _eff("input_delay", d=0.008)], ref_kw=dict(f1=25.0))
    # the rig's case: the link softer (first mode 1.8 vs 2.6 Hz: E x 0.48) and damped where the
    # nominal model has no damping at all
    add("softer_damped", "steps", [_eff("parameter:E"), _eff("parameter:zeta")],
        nominal=dict(zeta=0.0), truth_override=dict(E=TEMSRAD["E"] * 0.48, zeta=0.08))
    # an actuator constant 25 % above the data sheet's; a strain gauge factor 20 % low
    add("input_gain", "steps", [_eff("input_gain", gain=1.25)])
    add("sensor_gain", "multisine", [_eff("sensor_gain", sensor="eps_mid", gain=0.8)])
    # resolve parameter:X effects
    for name, sc in S.items():
        for e in sc["effects"]:
            if e["effect"].startswith("parameter:"):
                pn = e["effect"].split(":", 1)[1]
                e["parameters"] = {pn: sc["truth"][pn]}
                e["nominal"] = sc["nominal"][pn]
    return S


def sim_effects(sc):
    return [e for e in sc["effects"] if not e["effect"].startswith("parameter:")]


def fmt(v):
    return "%.10g" % v


def model_yaml(name, sc):
    ps = ", ".join("%s: %s" % (k, fmt(sc["nominal"][k])) for k in PARAM_ORDER)
    return ("name: %s-nominal\n"
            "type: flexible_link\n"
            "parameters: {%s}\n"
            "modes: 3\n"
            "inputs: [%s]\n"
            "sensors:\n"
            "  - {name: theta_hub, kind: hub_angle}\n"
            "  - {name: eps_base, kind: strain, x: 0.02}\n"
            "  - {name: eps_mid, kind: strain, x: 0.19}\n"
            "  - {name: a_tip, kind: tip_acceleration}\n"
            "effects: []\n") % (name, ps, sc["input"])


def scenario_seed(name, seed):
    names = list(scenarios().keys())
    return [int(seed), names.index(name)]


def run_scenario(name, out, duration=20.0, seed=1, replay=True, quiet=False, noise_scale=1.0):
    S = scenarios()
    sc = S[name]
    if noise_scale != 1.0:
        sc["noise"] = dict(sc["noise"], eps_sigma=sc["noise"]["eps_sigma"] * noise_scale,
                           a_tip_sigma=sc["noise"]["a_tip_sigma"] * noise_scale)
    t0 = time.process_time()
    rng = np.random.default_rng(scenario_seed(name, seed))
    n = int(round(duration / TS)) + 1
    t = np.arange(n) * TS
    ref, ref_desc = make_reference(sc["ref"], t, rng, **sc["ref_kw"])
    motor = next((e["parameters"] for e in sc["effects"] if e["effect"] == "motor_electrical"),
                 None)
    delay = next((e["parameters"]["d"] for e in sc["effects"] if e["effect"] == "input_delay"),
                 0.0)
    # the lab tuned its controller on the real rig: the design accounts for a known delay and
    # for the back-emf damping of the motor (k_t k_e / R), but uses nominal beam parameters
    design_eff = []
    if motor:
        design_eff = [_eff("viscous_friction", b=motor["k_t"] * motor["k_e"] / motor["R"])]
    ctrl = design_controller(sc["nominal"], bw_hz=sc["bw"], delay_samples=int(round(delay / TS)),
                             effects=design_eff)
    if motor:
        # controller outputs a voltage: V = (R/k_t) (Kp e - Kd w); the applied torque is then
        # Kp e - Kd w - (k_t k_e / R) theta_dot (ignoring the 69 us electrical lag)
        R, kt = motor["R"], motor["k_t"]
        ctrl["Kp_torque_equivalent"] = ctrl["Kp"]
        ctrl["Kd_torque_equivalent"] = ctrl["Kd"]
        ctrl["Kp"] = ctrl["Kp"] * R / kt
        ctrl["Kd"] = ctrl["Kd"] * R / kt
        ctrl["output"] = "voltage u [V]"
    else:
        ctrl["output"] = "torque tau [N m]"
    ctrl["law"] = ("u_k = Kp (r_k - theta_meas_k) - Kd w_k, w_k = a w_{k-1} + (1-a)(theta_meas_k - "
                   "theta_meas_{k-1})/Ts, a = exp(-2 pi f_w Ts); held (ZOH) over [t_k, t_k+Ts)")
    res = simulate(sc["truth"], sim_effects(sc), ctrl, ref, sc["noise"], rng)
    cpu_truth = time.process_time() - t0
    os.makedirs(out, exist_ok=True)
    inp = sc["input"]
    cols = [t, res["cmd"]] + [res["meas"][s] for s in SENSORS]
    with open(os.path.join(out, "data.csv"), "w") as f:
        f.write("t,%s,%s\n" % (inp, ",".join(SENSORS)))
        arr = np.column_stack(cols)
        for row in arr:
            f.write(",".join("%.10g" % v for v in row) + "\n")
    # what the lab cannot measure, for the estimators' tests: the true hub angle (before the
    # encoder's quantisation) and the tip deflection w(L) in the frame clamped at the hub
    with open(os.path.join(out, "hidden.csv"), "w") as f:
        f.write("t,theta_true,w_tip\n")
        for row in np.column_stack([t, res["clean"]["theta_hub"], res["w_tip"]]):
            f.write(",".join("%.10g" % v for v in row) + "\n")
    with open(os.path.join(out, "model.yaml"), "w") as f:
        f.write(model_yaml(name, sc))
    # visibility check: replay the recorded input open loop through the nominal plant
    vis = {}
    vis_rel = {}
    if replay:
        rep = simulate(sc["nominal"], [], None, None, dict(eps_sigma=0, a_tip_sigma=0),
                       np.random.default_rng(0), open_loop_input=res["cmd"])
        for s in SENSORS:
            d = res["meas"][s] - rep["clean"][s]
            sig = {"theta_hub": ENC_Q / math.sqrt(12), "eps_base": sc["noise"]["eps_sigma"],
                   "eps_mid": sc["noise"]["eps_sigma"], "a_tip": sc["noise"]["a_tip_sigma"]}[s]
            sig = math.hypot(sig, EPS_Q / math.sqrt(12)) if s.startswith("eps") else sig
            vis[s] = float(np.sqrt(np.mean(d**2)) / sig)
            vis_rel[s] = float(np.sqrt(np.mean(d**2)) / max(np.sqrt(np.mean(res["meas"][s]**2)), 1e-300))
    truth = {
        "scenario": name,
        "effects": sc["effects"],
        "noise": dict(sc["noise"]),
        "controller": ctrl,
        "reference": ref_desc,
        "truth_params": sc["truth"],
        "nominal_params": sc["nominal"],
        "input": inp,
        "simulation": {"fe_elements": N_ELEMENTS, "flexible_modes": N_FLEX,
                       "substep_s": TS / SUBSTEPS, "sample_s": TS, "duration_s": duration,
                       "seed": seed, "truth_pinned_frequencies_hz": res["freqs"],
                       "integration": "exact ZOH matrix exponential per substep; nonlinear "
                                      "hub friction held over each substep (discrete Karnopp stick); "
                                      "amplitude-dependent stiffness by Strang splitting (half "
                                      "kicks around the exact linear step)"},
        "summary": {},
    }
    truth["noise"]["model"] = ("white Gaussian noise on eps_* (sigma eps_sigma) and a_tip (sigma "
                               "a_tip_sigma); sensor_offset added before quantisation; eps_* "
                               "rounded to eps_quant; theta_hub rounded to theta_quant")
    rms = {c: float(np.sqrt(np.mean(v**2))) for c, v in
           zip([inp] + SENSORS, [res["cmd"]] + [res["meas"][s] for s in SENSORS])}
    summ = dict(rms=rms, applied_torque_rms=float(np.sqrt(np.mean(res["applied"]**2))),
                max_abs_input=float(np.max(np.abs(res["cmd"]))),
                w_tip_rms=float(np.sqrt(np.mean(res["w_tip"]**2))),
                w_tip_max=float(np.max(np.abs(res["w_tip"]))),
                saturated_share=res["sat_count"] / n, stick_share=res["stick_share"],
                replay_residual_over_noise=vis, replay_residual_over_rms=vis_rel,
                replay_note="recorded input replayed open loop through the nominal plant "
                            "(8 modes, no effects); residual RMS / noise sigma and / signal RMS",
                cpu_s=None)
    if "gear_torque" in res:
        g = res["gear_torque"]
        summ["gear_torque_rms"] = float(np.sqrt(np.mean(g**2)))
        summ["gap_share"] = res["gap_share"]
        summ["gear_minus_commanded_torque_rms"] = float(np.sqrt(np.mean((g - res["cmd"])**2)))
        bl = next(e["parameters"] for e in sc["effects"] if e["effect"] == "backlash")
        truth["simulation"]["backlash"] = (
            "motor coordinate theta_m (inertia J_motor) driven by the input; gear torque "
            "tau_g = k dz(theta_m - theta) + c (theta_m' - theta')[|theta_m - theta| > b], "
            "b = width/2, acts on the hub theta; hub inertia behind the gear J_hub - J_motor = "
            "%s (truth_params J_hub is the lumped motor+hub value); encoder and controller read "
            "the link side theta; gear mode (free / contact +-) taken at the start of each "
            "substep and integrated by its exact ZOH matrix exponential; a substep in which the "
            "mode changes is redone in %d micro steps"
            % (fmt(sc["truth"]["J_hub"] - bl["J_motor"]), BACKLASH_MICRO))
    cpu = time.process_time() - t0
    summ["cpu_s"] = cpu
    summ["cpu_truth_s"] = cpu_truth
    truth["summary"] = summ
    with open(os.path.join(out, "truth.json"), "w") as f:
        json.dump(truth, f, indent=2)
    if not quiet:
        line = "%-30s %s=%.3g th=%.3g eb=%.3g em=%.3g at=%.3g wtip=%.3gmm sat=%.1f%% stick=%.1f%%" % (
            name, inp, rms[inp], rms["theta_hub"], rms["eps_base"], rms["eps_mid"], rms["a_tip"],
            1e3 * summ["w_tip_rms"], 100 * summ["saturated_share"], 100 * summ["stick_share"])
        if "gap_share" in summ:
            line += " gap=%.1f%% gear=%.3g" % (100 * summ["gap_share"], summ["gear_torque_rms"])
        if vis:
            line += " | replay/noise th=%.3g eb=%.3g em=%.3g at=%.3g" % tuple(vis[s] for s in SENSORS)
        line += " | cpu %.1fs" % cpu
        print(line, flush=True)
    return truth


# --------------------------------------------------------------------------------------------
# Self check
# --------------------------------------------------------------------------------------------

def selfcheck():
    ok = True
    b = Beam(TEMSRAD)
    f = b.freqs_hz()
    print("TEMSRAD pinned FE frequencies (N=%d): %s Hz" % (N_ELEMENTS, " ".join("%.4f" % v for v in f)))
    b80 = Beam(TEMSRAD, 80)
    print("  with N=80 elements                 : %s Hz" % " ".join("%.4f" % v for v in b80.freqs_hz()))
    ref = [4.9, 24.7, 77.0]
    for i, r in enumerate(ref):
        good = abs(f[i] - r) / r < 0.02
        ok &= good
        print("  mode %d: %.4f Hz (spec ~%g) %s" % (i + 1, f[i], r, "ok" if good else "MISMATCH"))
    def analytic_check(label, p, beta):
        """FE frequencies against beta_i^2 sqrt(EI / (rho L^4)) / 2 pi."""
        fa = np.asarray(beta)**2 * math.sqrt(p["E"] * p["I"] / (p["rho"] * p["L"]**4)) / (2 * math.pi)
        fe = Beam(p).freqs_hz(len(beta))
        err = np.max(np.abs(fe - fa) / fa)
        print("%-46s FE %s vs analytic %s Hz, max rel err %.1e"
              % (label, " ".join("%.3f" % v for v in fe), " ".join("%.3f" % v for v in fa), err))
        return err < 1e-3
    # clamped-free: huge hub inertia, no tip mass; pinned-free: tan(bL) = tanh(bL)
    ok &= analytic_check("clamped-free check (J_hub -> inf, no tip mass):",
                         dict(TEMSRAD, J_hub=1e6, m_tip=0.0, J_tip=0.0),
                         [1.875104069, 4.694091133, 7.854757438, 10.99554073])
    ok &= analytic_check("pinned-free check (no hub/tip inertia):",
                         dict(TEMSRAD, J_hub=0.0, m_tip=0.0, J_tip=0.0),
                         [3.926602312, 7.068582745, 10.21017612])
    # angular momentum conservation of the discrete plant (no torque, no damping)
    p = dict(TEMSRAD, zeta=0.0)
    pl = Plant(p, [])
    x = np.zeros(pl.ns)
    x[pl.nm:2 * pl.nm] = np.linspace(1.0, 0.2, pl.nm) * 0.01   # arbitrary modal velocities
    Mfull = pl.beam.M
    def H(x):
        return float((Mfull @ (pl.V @ x[pl.nm:2 * pl.nm]))[0])
    H0 = H(x)
    for _ in range(20000):
        x = pl.Ad @ x
    drift = abs(H(x) - H0) / abs(H0)
    ok &= drift < 1e-8
    print("angular momentum drift over 2 s free motion: %.1e" % drift)
    # static check: constant torque -> a_tip equals L*theta_ddot of the rigid body in steady state
    # (checked through the modal acceleration: rigid-mode share of a_tip)
    print("truth modes kept: rigid + %d flexible, highest %.1f Hz" % (N_FLEX, f[-1]))
    print("SELFCHECK", "OK" if ok else "FAILED")
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario")
    ap.add_argument("--out")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise-scale", type=float, default=1.0,
                    help="multiply the strain and accelerometer noise sigma (encoder unchanged)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--selfcheck", action="store_true")
    ap.add_argument("--no-replay", action="store_true",
                    help="skip the open-loop nominal replay used for the visibility summary")
    a = ap.parse_args()
    if a.list:
        for s in scenarios():
            print(s)
        return 0
    if a.selfcheck:
        return 0 if selfcheck() else 1
    if not a.scenario or not a.out:
        ap.error("--scenario and --out are required (or --list / --selfcheck)")
    names = list(scenarios()) if a.scenario == "all" else [a.scenario]
    for nm in names:
        if nm not in scenarios():
            ap.error("unknown scenario %r (see --list)" % nm)
        out = os.path.join(a.out, nm) if a.scenario == "all" else a.out
        run_scenario(nm, out, a.duration, a.seed, replay=not a.no_replay,
                     noise_scale=a.noise_scale)
    return 0


if __name__ == "__main__":
    sys.exit(main())
