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
"""

from . import contract, messages, reference
from .contract import ContractMismatch, describe
from .link import Link, check_mirror
from .loop import PlantLost, Settings, bad_state, main, now_ns, run
from .messages import RotorCommand, State

__all__ = [
    "ContractMismatch",
    "Link",
    "PlantLost",
    "RotorCommand",
    "Settings",
    "State",
    "bad_state",
    "check_mirror",
    "contract",
    "describe",
    "main",
    "messages",
    "now_ns",
    "reference",
    "run",
]
