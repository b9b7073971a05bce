"""The pendulum's LQR as an FMI 3.0 Co-Simulation FMU, the way a controller designed in another
tool reaches the rig: `python -m pythonfmu3 build -f pendulum_lqr_fmi3.py pendulum.py`, then
`hil controller --fmu PendulumLqr.fmu` in a model's run.

Inputs `theta`, `omega` (the plant's outputs of the same names), output `u` (the plant's input):
u = m g l sin(theta_ref) - K [theta - theta_ref, omega], K the continuous LQR gain of the
pendulum linearized at theta_ref (Q = diag(q_theta, q_omega), R = r), solved at initialization in
closed form (the 2x2 Riccati equation of a companion-form system). The same law as
pendulum_lqr.py and pendulum-lqr/ (the same K to rounding).
"""

import math

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability

import pendulum


def lqr_gain(p, theta_ref, q_theta, q_omega, r):
    """K of x' = [[0, 1], [a1, a2]] x + [0, bb] u: the stabilizing P's p12 and p22 in closed form."""
    j = p["m"] * p["l"] ** 2
    a1, a2, bb = -(p["g"] / p["l"]) * math.cos(theta_ref), -p["b"] / j, 1.0 / j
    s = bb * bb / r
    p12 = (a1 + math.sqrt(a1 * a1 + s * q_theta)) / s
    p22 = (a2 + math.sqrt(a2 * a2 + s * (2.0 * p12 + q_omega))) / s
    return bb / r * p12, bb / r * p22


class PendulumLqr(Fmi3Slave):
    author = "hil"
    description = "An LQR balancing the pendulum at theta_ref, upright by default (FMI 3.0)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous))
        settings = dict(pendulum.PARAMETERS, theta_ref=pendulum.THETA_UPRIGHT, q_theta=100.0, q_omega=1.0, r=1.0)
        for name, value in settings.items():
            setattr(self, name, value)
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable))
        self.theta = 0.0
        self.omega = 0.0
        self.u = 0.0
        self.register_variable(Float64("theta", causality=Fmi3Causality.input))
        self.register_variable(Float64("omega", causality=Fmi3Causality.input))
        self.register_variable(Float64("u", causality=Fmi3Causality.output))
        self.k = (0.0, 0.0)

    def exit_initialization_mode(self):
        p = {name: getattr(self, name) for name in pendulum.PARAMETERS}
        self.k = lqr_gain(p, self.theta_ref, self.q_theta, self.q_omega, self.r)

    def do_step(self, current_time, step_size):
        u_ref = self.m * self.g * self.l * math.sin(self.theta_ref)
        self.u = u_ref - self.k[0] * (self.theta - self.theta_ref) - self.k[1] * self.omega
        self.time = current_time + step_size
        return True
