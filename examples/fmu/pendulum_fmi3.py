"""The pendulum as an FMI 3.0 Co-Simulation FMU: `python -m pythonfmu3 build -f pendulum_fmi3.py pendulum.py`."""

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability

import pendulum


class Pendulum3(Fmi3Slave):
    author = "hil"
    description = "A damped pendulum driven by a torque (FMI 3.0)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous))
        for name, value in pendulum.PARAMETERS.items():
            setattr(self, name, value)
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable))
        # Where it starts (rad from hanging down): a parameter, so a run can start it near upright.
        self.theta0 = pendulum.THETA0
        self.register_variable(Float64("theta0", causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable))
        self.u = 0.0
        self.theta = pendulum.THETA0
        self.omega = 0.0
        self.register_variable(Float64("u", causality=Fmi3Causality.input))
        self.register_variable(Float64("theta", causality=Fmi3Causality.output))
        self.register_variable(Float64("omega", causality=Fmi3Causality.output))

    def exit_initialization_mode(self):
        self.theta = self.theta0

    def do_step(self, current_time, step_size):
        p = {name: getattr(self, name) for name in pendulum.PARAMETERS}
        self.theta, self.omega = pendulum.rk4(p, self.u, self.theta, self.omega, step_size)
        self.time = current_time + step_size
        return True
