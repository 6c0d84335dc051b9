#!/usr/bin/env python3
"""A recording from a simulation: the chosen columns of a flexinv CSV with Gaussian noise added.

    python3 scripts/add_noise.py SIM.csv REC.csv [--seed N] COLUMN=SIGMA ...

Writes the columns in the order given (t first if listed), each plus SIGMA times a standard
normal draw (seeded: the same seed gives the same recording). SIGMA 0 copies the column.
"""
import argparse
import csv
import random
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sim")
    ap.add_argument("rec")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("columns", nargs="+", metavar="COLUMN=SIGMA")
    a = ap.parse_args()
    noise = {}
    for c in a.columns:
        name, _, sigma = c.partition("=")
        try:
            noise[name] = float(sigma or 0)
        except ValueError:
            sys.exit(f"add_noise: {c}: expected COLUMN=SIGMA with a number")
    rows = list(csv.DictReader(open(a.sim, newline="")))
    missing = [c for c in noise if rows and c not in rows[0]]
    if missing:
        sys.exit(f"add_noise: {a.sim} has no column {', '.join(missing)}")
    rng = random.Random(a.seed)
    with open(a.rec, "w") as f:
        f.write(",".join(noise) + "\n")
        for r in rows:
            f.write(",".join(repr(float(r[c]) + s * rng.gauss(0, 1)) for c, s in noise.items()) + "\n")


if __name__ == "__main__":
    main()
