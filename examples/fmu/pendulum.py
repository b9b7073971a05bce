"""A damped pendulum driven by a torque at its pivot: the dynamics both FMUs of this folder share.

theta is the angle from hanging down (rad), omega its rate (rad/s), u the torque (N m):

    m l^2 domega/dt = u - b omega - m g l sin(theta)

Each doStep integrates it over the communication step with one classic RK4 step, so an FMU
stepped at the plant's rate is the same arithmetic whatever tool steps it.
"""

import math

PARAMETERS = {"m": 1.0, "l": 0.5, "g": 9.81, "b": 0.1}
# The start angle of the FMUs (their parameter `theta0`).
THETA0 = 0.3
# Where the examples' controllers balance it: upright, the unstable equilibrium.
THETA_UPRIGHT = 3.141592653589793


def rates(p, u, theta, omega):
    return omega, (u - p["b"] * omega) / (p["m"] * p["l"] ** 2) - p["g"] / p["l"] * math.sin(theta)


def rk4(p, u, theta, omega, dt):
    k1 = rates(p, u, theta, omega)
    k2 = rates(p, u, theta + dt / 2 * k1[0], omega + dt / 2 * k1[1])
    k3 = rates(p, u, theta + dt / 2 * k2[0], omega + dt / 2 * k2[1])
    k4 = rates(p, u, theta + dt * k3[0], omega + dt * k3[1])
    return (
        theta + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        omega + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
    )
