"""An FMI 2.0 Co-Simulation FMU (PythonFMU) that fails on purpose, for tests/fmu.rs: its doStep
returns an error from t >= fail_at, its output `y` is NaN from t >= nan_at, its library crashes
the process (a segfault) at t >= crash_at (s, all three parameters), and its `label` output is a
string (a variable the rig's signals cannot carry)."""

import ctypes

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String


class Faulty(Fmi2Slave):
    description = "An FMU that fails on purpose"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fail_at = 1e9
        self.nan_at = 1e9
        self.crash_at = 1e9
        self.u = 0.0
        self.y = 0.0
        self.label = "faulty"
        for name in ("fail_at", "nan_at", "crash_at"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(String("label", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        if self.nan_at <= 0.0:
            self.y = float("nan")

    def do_step(self, current_time, step_size):
        if current_time >= self.crash_at:
            ctypes.string_at(0)  # reads address 0: SIGSEGV, as a broken model's C code would
        if current_time >= self.fail_at:
            return False
        t = current_time + step_size
        self.y = float("nan") if t >= self.nan_at else self.y + self.u * step_size
        return True
