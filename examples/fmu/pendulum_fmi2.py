"""The pendulum as an FMI 2.0 Co-Simulation FMU: `python -m pythonfmu build -f pendulum_fmi2.py pendulum.py`."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

import pendulum


class Pendulum(Fmi2Slave):
    author = "hil"
    description = "A damped pendulum driven by a torque (FMI 2.0)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, value in pendulum.PARAMETERS.items():
            setattr(self, name, value)
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        # Where it starts (rad from hanging down): a parameter, so a run can start it near upright.
        self.theta0 = pendulum.THETA0
        self.register_variable(Real("theta0", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.u = 0.0
        self.theta = pendulum.THETA0
        self.omega = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("theta", causality=Fmi2Causality.output))
        self.register_variable(Real("omega", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.theta = self.theta0

    def do_step(self, current_time, step_size):
        p = {name: getattr(self, name) for name in pendulum.PARAMETERS}
        self.theta, self.omega = pendulum.rk4(p, self.u, self.theta, self.omega, step_size)
        return True
