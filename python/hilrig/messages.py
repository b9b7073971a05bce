"""The contract's two messages as ctypes mirrors, laid out byte for byte as the Rust types.

Each has ``type_name()``: iceoryx2 matches a Python payload with the Rust one by that name, its
size and its alignment (``hil contract --json`` prints all three, and the tests hold these
mirrors to it).
"""

import ctypes


class State(ctypes.Structure):
    """Published by the plant every plant step (``hil::State/v1``, 176 bytes)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("session", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("sim_time", ctypes.c_double),
        ("publish_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        # [x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]: m, m/s, rad, rad/s.
        ("x", ctypes.c_double * 12),
        # The rotor speeds acting on the body (rad/s).
        ("omega", ctypes.c_double * 4),
    ]

    @staticmethod
    def type_name() -> str:
        return "hil::State/v1"


class RotorCommand(ctypes.Structure):
    """Published by the controller in answer to a State (``hil::RotorCommand/v1``, 104 bytes)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("session", ctypes.c_uint64),
        ("sim_time", ctypes.c_double),
        ("publish_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("omega", ctypes.c_double * 4),
        ("state_seq", ctypes.c_uint64),
        ("state_session", ctypes.c_uint64),
        ("state_publish_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "hil::RotorCommand/v1"


REQUEST = 1 << 0
END_OF_RUN = 1 << 1
FAILSAFE = 1 << 2
LOCKSTEP = 1 << 3
DIVERGED = 1 << 4
INVALID = 1 << 5
SATURATED = 1 << 8
STALE_INPUT = 1 << 9

FLAGS = {
    "REQUEST": REQUEST,
    "END_OF_RUN": END_OF_RUN,
    "FAILSAFE": FAILSAFE,
    "LOCKSTEP": LOCKSTEP,
    "DIVERGED": DIVERGED,
    "INVALID": INVALID,
    "SATURATED": SATURATED,
    "STALE_INPUT": STALE_INPUT,
}

_TYPES = {ctypes.c_uint64: "u64", ctypes.c_uint32: "u32", ctypes.c_double: "f64"}


def layout(t) -> dict:
    """A mirror's layout in the shape of ``hil contract --json``'s ``messages`` entries."""
    fields = []
    for name, ty in t._fields_:
        count = 1
        if hasattr(ty, "_length_"):
            count, ty = ty._length_, ty._type_
        fields.append(
            {
                "name": name,
                "offset": getattr(t, name).offset,
                "type": _TYPES.get(ty, ty.__name__),
                "count": count,
            }
        )
    return {
        "type_name": t.type_name(),
        "size": ctypes.sizeof(t),
        "align": ctypes.alignment(t),
        "fields": fields,
    }
