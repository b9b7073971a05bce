#!/usr/bin/env python3
"""The paper's centralized LQR, in Python with numpy, as the rig's controller.

K, Ū and the plant parameters come from `hil gains --law lqr --json`; the law is
U = Ū − K·(χ − χ_ref) on the paper's reference, then the inverse mixer of eq. (25) with the rotor
limits. In lockstep its flight equals the Rust `lqr`'s to 1e-9 m at every step (tested).

    hil run --sync lockstep --controller-cmd "target/venv/bin/python examples/python/lqr.py"
    hil run --sync triggered --wait spin --controller-cmd "target/venv/bin/python examples/python/lqr.py"

The run's settings come from the HIL_* environment variables `hil run` sets (docs/contract.md);
`hil` itself from HIL_EXE (else the `hil` in PATH).
"""

import json
import math
import os
import subprocess
import sys

import numpy as np

import hilrig


def gains() -> dict:
    cmd = [os.environ.get("HIL_EXE", "hil"), "gains", "--law", "lqr", "--json"]
    if os.environ.get("HIL_CONFIG"):
        cmd += ["--config", os.environ["HIL_CONFIG"]]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def wrap(a: float) -> float:
    """ψ folded into (−π, π], as the Rust law does."""
    if -math.pi < a <= math.pi:
        return a
    w = math.fmod(a + math.pi, 2 * math.pi)
    w = (w + 2 * math.pi if w < 0 else w) - math.pi
    return math.pi if w == -math.pi else w


class Lqr:
    name = "python-lqr"

    def __init__(self, g: dict, reference):
        self.k = np.array(g["K"], dtype=np.float64)
        self.u_bar = np.array(g["hover_inputs"], dtype=np.float64)
        p = g["params"]
        self.b, self.lb, self.d = p["b"], p["l"] * p["b"], p["d"]
        self.w_max = p["omega_max"]
        self.reference = reference

    def step(self, t, x, omega):
        r = self.reference.sample(t)
        (px, py, pz), (vx, vy, vz) = r.p, r.v
        s = x.tolist()
        # χ − χ_ref, the yaw error wrapped (hil_controller::law::tracking_error).
        e = np.array(
            [
                s[0] - px,
                s[1] - py,
                s[2] - pz,
                s[3] - vx,
                s[4] - vy,
                s[5] - vz,
                s[6],
                s[7],
                wrap(s[8] - r.psi),
                s[9],
                s[10],
                s[11] - r.dpsi,
            ]
        )
        u = (self.u_bar - self.k @ e).tolist()
        # The inverse mixer in closed form, each rotor clamped to [0, Ω_max].
        thrust = u[0] / (4.0 * self.b)
        roll = u[1] / (2.0 * self.lb)
        pitch = u[2] / (2.0 * self.lb)
        yaw = u[3] / (4.0 * self.d)
        squared = (
            thrust - pitch - yaw,
            thrust - roll + yaw,
            thrust + pitch - yaw,
            thrust + roll + yaw,
        )
        top = self.w_max * self.w_max
        return [
            0.0 if not (w >= 0.0) else (self.w_max if w > top else math.sqrt(w)) for w in squared
        ]


if __name__ == "__main__":
    if os.environ.get("HIL_REFERENCE", "paper") != "paper":
        print("error: HIL_REFERENCE: this example tracks the paper reference only", file=sys.stderr)
        sys.exit(2)
    sys.exit(hilrig.main(Lqr(gains(), hilrig.reference.paper())))
