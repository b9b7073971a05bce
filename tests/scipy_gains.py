#!/usr/bin/env python3
"""Checks `hil gains` against an independent computation with SciPy.

The hover linearization is written out here from the ERRATA (not read from the project), the
Riccati equations are solved by scipy.linalg.solve_continuous_are, and the fl cascade
polynomials are ERRATA 31's. Usage: scipy_gains.py PATH/TO/hil. Exits non-zero on a mismatch.
"""

import json
import subprocess
import sys

import numpy as np
from scipy.linalg import solve_continuous_are

M, IX, IY, IZ, G = 1.0, 8.1e-3, 8.1e-3, 14.2e-3, 9.81
Q = 0.1 * np.eye(12)
R = np.diag([0.1, 10.0, 100.0, 10.0])
REL = 1e-6
failures = []


def hil_gains(hil, law):
    out = subprocess.run([hil, "gains", "--law", law, "--json"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def hover_ab():
    a = np.zeros((12, 12))
    for pos, vel in [(0, 3), (1, 4), (2, 5), (6, 9), (7, 10), (8, 11)]:
        a[pos, vel] = 1.0
    a[3, 7] = G  # x'' = g theta
    a[4, 6] = -G  # y'' = -g phi
    b = np.zeros((12, 4))
    b[5, 0], b[9, 1], b[10, 2], b[11, 3] = 1 / M, 1 / IX, 1 / IY, 1 / IZ
    return a, b


def lqr(a, b, q, r):
    p = solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p), p


def close(name, ours, theirs, rel=REL):
    ours, theirs = np.asarray(ours, float), np.asarray(theirs, float)
    scale = np.max(np.abs(theirs))
    # Entry-wise relative error; entries that are zero in exact arithmetic (|x| < 1e-9 of the
    # largest; both solvers leave rounding noise there) are judged against the largest entry.
    nonzero = np.abs(theirs) > 1e-9 * scale
    denom = np.where(nonzero, np.abs(theirs), scale)
    err = np.max(np.abs(ours - theirs) / denom)
    status = "ok" if err <= rel else "MISMATCH"
    print(f"{status:8} {name}: max relative difference {err:.2e}")
    if err > rel:
        failures.append(name)


def sorted_eig(e):
    e = np.asarray(e)
    if e.ndim == 2:
        e = e[:, 0] + 1j * e[:, 1]
    return e[np.lexsort((e.imag, e.real))]


def main(hil):
    a, b = hover_ab()
    k, _ = lqr(a, b, Q, R)
    eig = np.linalg.eigvals(a - b @ k)
    for law in ["lqr", "dlqr"]:
        rep = hil_gains(hil, law)
        close(f"{law} K", rep["K"], k)
        close(f"{law} eigenvalues", sorted_eig(rep["eigenvalues"]).view(float), sorted_eig(eig).view(float))
        res = rep["riccati_residual"]
        print(f"{'ok' if res < 1e-9 else 'MISMATCH':8} {law} riccati_residual {res:.2e} < 1e-9")
        if not res < 1e-9:
            failures.append(f"{law} residual")
    # lqi: the same pair augmented with the integrals of x, y, z and psi, Q = 0.1 I16.
    aa = np.zeros((16, 16))
    aa[:12, :12] = a
    for i, s in enumerate([0, 1, 2, 8]):
        aa[12 + i, s] = 1.0
    ba = np.vstack([b, np.zeros((4, 4))])
    ki, _ = lqr(aa, ba, 0.1 * np.eye(16), R)
    rep = hil_gains(hil, "lqi")
    close("lqi K", rep["K"], ki)
    close("lqi eigenvalues", sorted_eig(rep["eigenvalues"]).view(float), sorted_eig(np.linalg.eigvals(aa - ba @ ki)).view(float))
    if not rep["riccati_residual"] < 1e-9:
        failures.append("lqi residual")
    rep = hil_gains(hil, "dlqr")
    subs = {"x_theta": ([0, 3, 7, 10], 2), "y_phi": ([1, 4, 6, 9], 1), "z": ([2, 5], 0), "psi": ([8, 11], 3)}
    for s in rep["subsystems"]:
        idx, inp = subs[s["name"]]
        ks, _ = lqr(a[np.ix_(idx, idx)], b[np.ix_(idx, [inp])], Q[np.ix_(idx, idx)], R[np.ix_([inp], [inp])])
        close(f"dlqr {s['name']} K", s["K"], ks[0])
        if s["input"] != f"u{inp + 1}":
            failures.append(f"dlqr {s['name']} input {s['input']}")

    for law, poly in [("fl", [1, 10.95, 54.238, 75.002, 31.6]), ("fl-paper", [1, 10.95, 10, 40.4, 31.6])]:
        rep = hil_gains(hil, law)
        if rep["attitude_gains"] != [10.0, 10.95] or rep["position_gains"] != [3.16, 4.04]:
            failures.append(f"{law} gains are not Table II's: {rep['attitude_gains']}, {rep['position_gains']}")
        close(f"{law} x-loop eigenvalues", sorted_eig(rep["eigenvalues"]).view(float), sorted_eig(np.roots(poly)).view(float))
        unstable = any(e[0] > 0 for e in rep["eigenvalues"])
        if unstable != (law == "fl-paper"):
            failures.append(f"{law} stability")

    if failures:
        print("FAILED:", ", ".join(failures))
        sys.exit(1)
    print("all gains agree with SciPy")


if __name__ == "__main__":
    main(sys.argv[1])
