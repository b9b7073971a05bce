"""hilrig: bring your own controller, in Python, to the hil rig.

The contract's messages as ctypes mirrors (``hilrig.State``, ``hilrig.RotorCommand``), and a
loop that joins a run and answers the plant (``hilrig.run``), by the protocol of
docs/contract.md::

    import hilrig

    class Hover:
        name = "hover"
        def step(self, t, x, omega):
            return [212.7, 212.7, 212.7, 212.7]

    hilrig.main(Hover())   # the run's settings from HIL_* (what `hil run --controller-cmd` sets)

A run whose plant is any model (an FMU) speaks ``hilrig.Signals`` both ways, by signal name
(``hilrig.run_model``, ``hilrig.main_model``; the names from HIL_MODEL_OUTPUTS and
HIL_MODEL_INPUTS)::

    class Hold:
        name = "hold"
        def step(self, t, y):
            return {"u": -2.0 * y["theta"]}

    hilrig.main_model(Hold())
"""

from . import contract, messages, model, reference
from .contract import ContractMismatch, describe
from .link import Link, ModelLink, check_mirror
from .loop import PlantLost, Settings, bad_state, main, now_ns, run
from .messages import MAX_SIGNALS, RotorCommand, Signals, State, layout_hash
from .model import (
    BadAnswer,
    ModelNames,
    SignalView,
    UnknownSignal,
    bad_signals,
    main_model,
    run_model,
)

__all__ = [
    "BadAnswer",
    "ContractMismatch",
    "Link",
    "MAX_SIGNALS",
    "ModelLink",
    "ModelNames",
    "PlantLost",
    "RotorCommand",
    "Settings",
    "SignalView",
    "Signals",
    "State",
    "UnknownSignal",
    "bad_signals",
    "bad_state",
    "check_mirror",
    "contract",
    "describe",
    "layout_hash",
    "main",
    "main_model",
    "messages",
    "model",
    "now_ns",
    "reference",
    "run",
    "run_model",
]
