#!/usr/bin/python3
"""A recording of a two-link flexible arm with base strain gauges, for docs/real_data.md.

No measured two-link flexible arm is in ../shared/data/, so the "rig" is flexinv's own serial-arm
model made finer than the one under test: 6 modes per link (the model under test has 2) and the
second link's true modulus (the model file's is 30 % high, as a wrong data-sheet value would be).
The torques are smooth multisines (0.4-9 Hz, open loop), the joint encoders 16-bit, the gauges
with white noise of 2e-7. The truth is not independent of the model here (the single-link truth
simulator of tests/truth/ is); what it shows is the workflow and what the diagnosis names.

    /usr/bin/python3 scripts/data/two_link_recording.py MODEL.yaml OUT_DIR [FLEXINV]

writes OUT_DIR/truth.yaml, OUT_DIR/u.csv (t, tau1, tau2), OUT_DIR/sim.csv (flexinv simulate) and
OUT_DIR/data.csv (t, tau1, tau2, q1, q2, eps1, eps2).
"""
import math
import os
import re
import subprocess
import sys

import numpy as np


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    model, out = sys.argv[1], sys.argv[2]
    flexinv = sys.argv[3] if len(sys.argv) > 3 else "build/clients/flexinv"
    os.makedirs(out, exist_ok=True)
    text = open(model).read()
    # The truth: 6 modes per link, the second link's modulus 70 GPa (aluminium).
    truth = re.sub(r"modes: \d+", "modes: 6", text)
    truth = re.sub(r"(- \{length: 0\.5, flexible: \{E: )[0-9.e]+(.*# link 2)", r"\g<1>70e9\2", truth)
    if truth.count("E: 70e9") != 2:
        sys.exit("%s: expected two links, the second marked '# link 2'" % model)
    with open(os.path.join(out, "truth.yaml"), "w") as f:
        f.write(truth)
    t = np.arange(3001) * 1e-3
    tau1 = 0.004 * (np.sin(2 * math.pi * 0.7 * t) + 0.5 * np.sin(2 * math.pi * 3.1 * t + 1) +
                    0.3 * np.sin(2 * math.pi * 8.9 * t))
    tau2 = 0.002 * (np.sin(2 * math.pi * 1.1 * t + 0.5) + 0.5 * np.sin(2 * math.pi * 4.3 * t) +
                    0.3 * np.sin(2 * math.pi * 7.7 * t + 2))
    np.savetxt(os.path.join(out, "u.csv"), np.column_stack([t, tau1, tau2]), delimiter=",",
               header="t,tau1,tau2", comments="", fmt="%.12g")
    subprocess.run([flexinv, "simulate", os.path.join(out, "truth.yaml"), "-i",
                    os.path.join(out, "u.csv"), "-o", os.path.join(out, "sim.csv"), "--rtol", "1e-9"],
                   check=True)
    with open(os.path.join(out, "sim.csv")) as f:
        header = f.readline().strip().split(",")
    sim = np.loadtxt(os.path.join(out, "sim.csv"), delimiter=",", skiprows=1)
    col = {name: sim[:, header.index(name)] for name in ("q1", "q2", "eps1", "eps2")}
    rng = np.random.default_rng(7)
    quantum = 2 * math.pi / 65536
    data = [t, tau1, tau2] + [quantum * np.round(col[q] / quantum) for q in ("q1", "q2")] + \
           [col[e] + 2e-7 * rng.standard_normal(len(t)) for e in ("eps1", "eps2")]
    np.savetxt(os.path.join(out, "data.csv"), np.column_stack(data), delimiter=",",
               header="t,tau1,tau2,q1,q2,eps1,eps2", comments="", fmt="%.12g")
    print("%s: %d samples at 1 kHz (truth: %s)" % (os.path.join(out, "data.csv"), len(t),
                                                   os.path.join(out, "truth.yaml")))


if __name__ == "__main__":
    main()
