#!/usr/bin/env python3
"""An LQR that balances the damped pendulum of this folder (pendulum.py, the FMUs' dynamics)
upright, its unstable equilibrium, as the controller of a model's run (hilrig's Signals/v1, by
name), the pendulum started near it:

    hil run --fmu Pendulum.fmu --fmu-preload $LIBPYTHON --sync lockstep --param theta0=2.84 \\
        --controller-cmd "target/venv/bin/python examples/fmu/pendulum_lqr.py"

theta is the angle from hanging down (rad), omega its rate, u the torque at the pivot (N m):
m l^2 domega/dt = u - b omega - m g l sin(theta). The law holds THETA_REF by the torque that
balances gravity there plus the continuous-time LQR of the linearization at THETA_REF:

    u = m g l sin(THETA_REF) - K [theta - THETA_REF, omega]
    A = [[0, 1], [-(g/l) cos(THETA_REF), -b/(m l^2)]],  B = [[0], [1/(m l^2)]]
    Q = diag(100, 1),  R = 1

K = R^-1 B^T P, P the stabilizing solution of the Riccati equation
A^T P + P A - P B R^-1 B^T P + Q = 0, solved here at start with numpy alone (the stable
invariant subspace of the Hamiltonian, then Newton-Kleinman steps) and refused unless its
residual is below 1e-9. The run's settings and the signal names come from the HIL_* variables
`hil run` sets (HIL_MODEL_OUTPUTS must name theta and omega, HIL_MODEL_INPUTS u); stdout carries
nothing but the report (HIL_JSON=1).
"""

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pendulum import PARAMETERS, THETA_UPRIGHT  # noqa: E402  (the folder's model, beside this file)

import hilrig  # noqa: E402

THETA_REF = THETA_UPRIGHT
Q = np.diag([100.0, 1.0])
R = np.array([[1.0]])
RESIDUAL_MAX = 1e-9


def linearization(p: dict, theta_ref: float):
    """A, B of the pendulum about the equilibrium theta_ref (held by its gravity torque)."""
    inertia = p["m"] * p["l"] ** 2
    a = np.array([[0.0, 1.0], [-(p["g"] / p["l"]) * math.cos(theta_ref), -p["b"] / inertia]])
    b = np.array([[0.0], [1.0 / inertia]])
    return a, b


def care_residual(a, b, q, r, p) -> float:
    return float(np.max(np.abs(a.T @ p + p @ a - p @ b @ np.linalg.solve(r, b.T) @ p + q)))


def _lyapunov(a, q):
    """X with a^T X + X a + q = 0 (a Kronecker solve: fine for a 2x2)."""
    n = a.shape[0]
    eye = np.eye(n)
    m = np.kron(eye, a.T) + np.kron(a.T, eye)
    x = np.linalg.solve(m, -q.reshape(-1, order="F")).reshape((n, n), order="F")
    return (x + x.T) / 2


def care(a, b, q, r):
    """The stabilizing solution P of A^T P + P A - P B R^-1 B^T P + Q = 0."""
    n = a.shape[0]
    s = b @ np.linalg.solve(r, b.T)
    h = np.block([[a, -s], [-q, -a.T]])
    w, v = np.linalg.eig(h)
    stable = v[:, w.real < 0]
    if stable.shape[1] != n:
        raise ValueError(f"the Hamiltonian has {stable.shape[1]} stable eigenvalues, not {n}")
    p = np.real(stable[n:] @ np.linalg.inv(stable[:n]))
    p = (p + p.T) / 2
    # Newton-Kleinman from that (stabilizing) guess: each step solves a Lyapunov equation of the
    # closed loop; it converges quadratically and polishes the eigenvectors' rounding.
    for _ in range(8):
        k = np.linalg.solve(r, b.T @ p)
        ak = a - b @ k
        p = _lyapunov(ak, q + k.T @ r @ k)
        if care_residual(a, b, q, r, p) < RESIDUAL_MAX * 1e-3:
            break
    return p


def lqr_gain(p_model: dict, theta_ref: float):
    a, b = linearization(p_model, theta_ref)
    p = care(a, b, Q, R)
    residual = care_residual(a, b, Q, R, p)
    if not residual < RESIDUAL_MAX:
        raise ValueError(
            f"the Riccati solution's residual is {residual:.3e}, over {RESIDUAL_MAX:g}"
        )
    k = np.linalg.solve(R, b.T @ p)
    if not np.all(np.linalg.eigvals(a - b @ k).real < 0):
        raise ValueError("the LQR gain does not stabilize the linearization")
    return k[0], p, residual


class PendulumLqr:
    name = "pendulum-lqr"

    def __init__(self, p: dict = PARAMETERS, theta_ref: float = THETA_REF):
        k, _, self.residual = lqr_gain(p, theta_ref)
        self.k_theta, self.k_omega = float(k[0]), float(k[1])
        self.theta_ref = theta_ref
        self.u_ref = p["m"] * p["g"] * p["l"] * math.sin(theta_ref)

    def step(self, t, y):
        # Plain floats: two products do not pay for numpy's call overhead at every tick.
        return {
            "u": self.u_ref
            - self.k_theta * (y["theta"] - self.theta_ref)
            - self.k_omega * y["omega"]
        }


if __name__ == "__main__":
    try:
        law = PendulumLqr()
    except (ValueError, np.linalg.LinAlgError) as e:
        print(f"error: the LQR gain: {e}", file=sys.stderr)
        sys.exit(2)
    sys.exit(hilrig.main_model(law))
