"""The stable-inversion BVP exported by flexinv_bvp_bench, solved by scipy.integrate.solve_bvp.

Usage: /usr/bin/python3 bvp_scipy.py DIR   (DIR holds problem.json, forcing.csv,
flexinv_solution.csv). Prints one JSON line: time_s (best of 3), nodes, status, max_diff
(largest |x - x_flexinv| on flexinv's output grid)."""
import json
import sys
import time

import numpy as np
from scipy.integrate import solve_bvp
from scipy.interpolate import CubicSpline

d = sys.argv[1]
P = json.load(open(f"{d}/problem.json"))
A, Ws, Wu = (np.array(P[k]) for k in ("A", "Ws", "Wu"))
xr0, xr1 = np.array(P["xr0"]), np.array(P["xr1"])
G = np.loadtxt(f"{d}/forcing.csv", delimiter=",", skiprows=1)
g = CubicSpline(G[:, 0], G[:, 1:], axis=0)
n = A.shape[0]


def fun(x, y):
    return A @ (y - xr0[:, None]) + g(x).T


def jac(x, y):
    return np.repeat(A[:, :, None], x.size, axis=2)


def bc(ya, yb):
    return np.concatenate([Ws @ (ya - xr0), Wu @ (yb - xr1)])


mesh, guess = np.array(P["mesh"]), np.array(P["guess"])
best, sol = np.inf, None
for _ in range(3):
    t0 = time.perf_counter()
    sol = solve_bvp(fun, bc, mesh, guess, fun_jac=jac, tol=P["tol"], max_nodes=P["max_nodes"])
    best = min(best, time.perf_counter() - t0)
X = np.loadtxt(f"{d}/flexinv_solution.csv", delimiter=",", skiprows=1)
diff = np.max(np.abs(sol.sol(X[:, 0]).T - X[:, 1:]))
print(json.dumps({"time_s": best, "nodes": int(sol.x.size), "status": int(sol.status),
                  "max_diff": float(diff)}))
