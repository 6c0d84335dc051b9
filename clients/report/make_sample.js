#!/usr/bin/env node
// Writes sample_report.json: made-up but plausible numbers in the REPORT schema of the
// `flexinv validate|diagnose` HTML report (2 strain sensors + hub torque, 2000 points, 3 findings).
// Usage: node make_sample.js [OUT.json]   (deterministic: fixed random seed)
"use strict";
const fs = require("fs");
const path = require("path");

let seed = 12345;
function rnd() { seed = (seed * 1103515245 + 12345) % 2147483648; return seed / 2147483648; }
function gauss() { let u = 0, v = 0; while (u === 0) u = rnd(); v = rnd(); return Math.sqrt(-2 * Math.log(u)) * Math.cos(2 * Math.PI * v); }
const r6 = (v) => Number(v.toPrecision(5));

const N = 2000, T_END = 20, dt = T_END / N;
const t = Array.from({ length: N }, (_, i) => i * dt);

// Hub motion: four rest-to-rest moves (smoothstep of order 7), ±0.8 rad.
function moves(tt) {
  const segs = [[0.5, 3.0, 0, 0.8], [5.0, 7.5, 0.8, -0.4], [10.5, 13.0, -0.4, 0.6], [15.0, 17.5, 0.6, 0]];
  let q = 0, qd = 0, qdd = 0;
  for (const [a, b, q0, q1] of segs) {
    if (tt < a) { if (a === segs[0][0]) q = q0; break; }
    const T = b - a, s = Math.min(1, (tt - a) / T), d = q1 - q0;
    // 35s^4 - 84s^5 + 70s^6 - 20s^7
    const p = 35 * s ** 4 - 84 * s ** 5 + 70 * s ** 6 - 20 * s ** 7;
    const dp = (140 * s ** 3 - 420 * s ** 4 + 420 * s ** 5 - 140 * s ** 6) / T;
    const ddp = (420 * s ** 2 - 1680 * s ** 3 + 2100 * s ** 4 - 840 * s ** 5) / (T * T);
    q = q0 + d * p; qd = tt < b ? d * dp : 0; qdd = tt < b ? d * ddp : 0;
  }
  return [q, qd, qdd];
}
const hub = t.map(moves);

// Modal strain response to hub acceleration (semi-implicit Euler on a fine sub-step).
function modal(modes) {
  const out = new Array(N).fill(0);
  const st = modes.map(() => [0, 0]);
  const sub = 20, h = dt / sub;
  for (let i = 0; i < N; i++) {
    for (let k = 0; k < sub; k++) {
      const acc = moves(t[i] + k * h)[2];
      modes.forEach((m, j) => {
        const w = 2 * Math.PI * m.f, s = st[j];
        const a = -2 * m.z * w * s[1] - w * w * s[0] - m.g * acc;
        s[1] += h * a; s[0] += h * s[1];
      });
    }
    out[i] = modes.reduce((acc, m, j) => acc + m.c * st[j][0], 0);
  }
  return out;
}
const measModes = [{ f: 4.9, z: 0.03, g: 1, c: 6.0e-3 }, { f: 24.7, z: 0.012, g: 1, c: 2.5e-2 }];
const modelModes = [{ f: 4.8, z: 0.034, g: 1, c: 5.4e-3 }, { f: 24.5, z: 0.015, g: 1, c: 2.5e-2 }];
const midScale = 0.55;

const epsBaseM = modal(measModes), epsBaseMod = modal(modelModes);
const epsMidM = epsBaseM.map((v, i) => midScale * v + 3e-7 * Math.sin(2 * Math.PI * 31.2 * t[i]));
const epsMidMod = epsBaseMod.map((v) => midScale * v);

const J = 0.062, b = 0.011, tauC = 0.031, kEps = 40;
const sgn = (v) => Math.tanh(v / 0.01);
const tauMeas = hub.map(([, qd, qdd], i) => J * qdd + b * qd + tauC * sgn(qd) + kEps * epsBaseM[i] + 0.0015 * gauss());
const tauModel = hub.map(([, qd, qdd], i) => J * qdd + 0.7 * b * qd + kEps * epsBaseMod[i]);

const noisy = (a, s) => a.map((v) => r6(v + s * gauss()));
const measured = { eps_base: noisy(epsBaseM, 2.5e-7), eps_mid: noisy(epsMidM, 2e-7), tau: tauMeas.map(r6) };
const model = { eps_base: epsBaseMod.map(r6), eps_mid: epsMidMod.map(r6), tau: tauModel.map(r6) };

// "after" = model with each candidate effect fitted and added.
const afterCoulomb = {
  eps_base: epsBaseMod.map((v, i) => r6(v + 0.15 * (epsBaseM[i] - v))),
  eps_mid: epsMidMod.map((v, i) => r6(v + 0.15 * (midScale * epsBaseM[i] - v))),
  tau: hub.map(([, qd], i) => r6(tauModel[i] + 0.3 * b * qd + 0.0305 * sgn(qd))),
};
const afterViscous = {
  eps_base: epsBaseMod.map(r6), eps_mid: epsMidMod.map(r6),
  tau: hub.map(([, qd], i) => r6(tauModel[i] + 1.9 * b * qd)),
};
const afterBacklash = {
  eps_base: epsBaseMod.map((v, i) => r6(v + 0.05 * (epsBaseM[i] - v))),
  eps_mid: epsMidMod.map(r6),
  tau: hub.map(([, qd], i) => r6(tauModel[i] + 0.008 * sgn(qd))),
};

// Spectra (score window, 0.25 Hz resolution up to 150 Hz) of measured signal and residual.
const F = Array.from({ length: 600 }, (_, i) => (i + 1) * 0.25);
function resonance(f, f0, z) { const r = f / f0; return 1 / Math.sqrt((1 - r * r) ** 2 + (2 * z * r) ** 2); }
function spec(parts, floor) {
  return F.map((f) => r6(parts.reduce((a, [A, f0, z]) => a + A * resonance(f, f0, z), 0) / (1 + f / 2) + floor * (0.6 + 0.8 * rnd())));
}
const spectra = {
  f: F.map(r6),
  measured: {
    eps_base: spec([[4e-5, 4.9, 0.03], [6e-6, 24.7, 0.012], [4e-7, 77.0, 0.01]], 2e-8),
    eps_mid: spec([[2.2e-5, 4.9, 0.03], [3e-6, 24.7, 0.012], [3e-7, 31.2, 0.004]], 2e-8),
    tau: spec([[2e-2, 0.4, 0.5], [1.5e-3, 4.9, 0.03], [2e-4, 24.7, 0.012]], 5e-6),
  },
  residual: {
    eps_base: spec([[4e-6, 4.9, 0.03], [8e-7, 24.7, 0.012], [5e-8, 31.2, 0.004]], 1e-8),
    eps_mid: spec([[2e-6, 4.9, 0.03], [3e-7, 31.2, 0.004]], 1e-8),
    tau: spec([[1.2e-2, 0.4, 0.7], [2e-4, 4.9, 0.03]], 4e-6),
  },
  model_modes_hz: [4.8, 24.5, 76.4],
  peaks: {
    eps_base: [{ f_hz: 31.2, amplitude: 1.1e-6 }],
    eps_mid: [{ f_hz: 31.2, amplitude: 2.6e-6 }],
    tau: [{ f_hz: 0.5, amplitude: 4.1e-2 }],
  },
};

function nrmse(a, b, t0, t1) {
  let se = 0, n = 0, lo = Infinity, hi = -Infinity;
  for (let i = 0; i < N; i++) if (t[i] >= t0 && t[i] < t1) { se += (a[i] - b[i]) ** 2; n++; lo = Math.min(lo, a[i]); hi = Math.max(hi, a[i]); }
  return r6(Math.sqrt(se / n) / (hi - lo));
}
function maxErr(a, b) {
  let m = 0, at = 0;
  for (let i = 0; i < N; i++) { const e = Math.abs(a[i] - b[i]); if (e > m) { m = e; at = t[i]; } }
  return [r6(m), r6(at)];
}
const names = ["eps_base", "eps_mid", "tau"];
const units = { eps_base: "-", eps_mid: "-", tau: "N·m" };
const nr = Object.fromEntries(names.map((n) => [n, nrmse(measured[n], model[n], 10, 20)]));
const sensors = names.map((n) => {
  const [me, tme] = maxErr(measured[n], model[n]);
  const s = { name: n, unit: units[n], nrmse: nr[n], max_error: me, t_max_error: tme };
  if (n !== "tau") {
    s.measured_modes = [{ f_hz: 4.9, zeta: 0.03 }, { f_hz: 24.7, zeta: 0.012 }];
    s.model_modes = [{ f_hz: 4.8, zeta: 0.034 }, { f_hz: 24.5, zeta: 0.015 }];
  }
  return s;
});

const report = {
  title: "flexinv diagnose — temsrad-arm vs data.csv",
  command: "diagnose",
  model: { name: "temsrad-arm", file: "examples/models/temsrad_arm.yaml" },
  data: { file: "data.csv", rows: 20000, rate_hz: 1000 },
  approach: "The flexible dynamics of the model were driven by the measured hub motion (angle, velocity and " +
    "acceleration from the encoder), so the strain channels compare elastic behaviour alone; the hub torque " +
    "was compared through the torque balance at the hub (inertia, viscous friction and the elastic reaction). " +
    "Each candidate effect was fitted, and the best cross-validated over 5 folds of 0.4 s blocks. " +
    "Series are shown decimated to 100 Hz; spectra are from the full-rate data.",
  split: { folds: 5, blocks: Array.from({ length: 50 }, (_, b) => [0.4 * b, 0.4 * (b + 1), b % 5]) },
  baseline: { score: 0.41, nrmse: nr },
  sensors,
  series: {
    t: t.map(r6), measured, model,
    after: { coulomb_friction: afterCoulomb, viscous_friction: afterViscous, gear_backlash: afterBacklash },
  },
  spectra,
  findings: [
    { effect: "viscous_friction", label: "viscous_friction", parameters: { b_extra: 0.0209 }, uncertainty: { b_extra: 0.0031 },
      score_after: 0.33, improvement: 0.195, explained: 0.41, ranked: 0.5, cross_validated: true,
      channels: [{ channel: "tau", explained: 0.41, folds_better: 5, evidence: false, harmed: false }],
      evidence: "residual hub torque correlates with velocity (r = 0.71), but leaves a step at each reversal" },
    { effect: "coulomb_friction", label: "coulomb_friction", parameters: { tau_c: 0.031, v_eps: 0.01 }, uncertainty: { tau_c: 0.002, v_eps: 0.004 },
      score_after: 0.08, improvement: 0.805, explained: 0.97, ranked: 3.1, cross_validated: true,
      channels: [{ channel: "tau", explained: 0.97, folds_better: 5, evidence: true, harmed: false }],
      evidence: "residual hub torque follows sign(velocity): steps of ±0.031 N·m at every reversal, flat in between" },
    { effect: "gear_backlash", label: "gear_backlash", parameters: { gap_rad: 0.0012 }, uncertainty: { gap_rad: 0.0009 },
      score_after: 0.38, improvement: 0.073, explained: 0.08, ranked: 0.1, cross_validated: false,
      flags: ["gap_rad = 0.0012 is at its search bound [0.0012, 0.05]: the best value may lie beyond it"],
      evidence: "small transient at reversals; gap not significant (uncertainty ~ value)" },
  ],
  verdict: "coulomb_friction",
  evidence_channels: ["tau"],
};

const out = process.argv[2] || path.join(__dirname, "sample_report.json");
fs.writeFileSync(out, JSON.stringify(report) + "\n");
console.log(`${out}: ${fs.statSync(out).size} bytes`);
