"""The contract's messages as ctypes mirrors, laid out byte for byte as the Rust types: the
quadrotor's State and RotorCommand, and Signals, the one message of a run whose plant is any
model (an FMU), both ways.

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


# The most values one Signals holds (the Rust `hil_link::signals::MAX_SIGNALS`).
MAX_SIGNALS = 48


class Signals(ctypes.Structure):
    """A model's outputs from the plant, or its inputs from the controller in answer
    (``hil::Signals/v1``, 472 bytes): the header of a State, then ``count`` named values in the
    run's order (``HIL_MODEL_OUTPUTS`` / ``HIL_MODEL_INPUTS``), ``layout`` the hash of those
    names (``layout_hash``)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("session", ctypes.c_uint64),
        # An answer: the step, sim_time and identity of the Signals it answers.
        ("step", ctypes.c_uint64),
        ("sim_time", ctypes.c_double),
        ("publish_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("count", ctypes.c_uint32),
        ("layout", ctypes.c_uint64),
        ("answer_seq", ctypes.c_uint64),
        ("answer_session", ctypes.c_uint64),
        ("answer_publish_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
        ("values", ctypes.c_double * MAX_SIGNALS),
    ]

    @staticmethod
    def type_name() -> str:
        return "hil::Signals/v1"


_FNV_OFFSET = 0xCBF29CE484222325
_FNV_PRIME = 0x100000001B3
_U64 = (1 << 64) - 1


def fnv1a64(data: bytes, h: int = _FNV_OFFSET) -> int:
    """FNV-1a, 64 bits (the published test vectors; `python -m doctest python/hilrig/messages.py`
    runs these checks):

    >>> hex(fnv1a64(b""))
    '0xcbf29ce484222325'
    >>> hex(fnv1a64(b"a"))
    '0xaf63dc4c8601ec8c'
    >>> hex(fnv1a64(b"foobar"))
    '0x85944171f73967e8'
    """
    for b in data:
        h = ((h ^ b) * _FNV_PRIME) & _U64
    return h


def layout_hash(outputs, inputs) -> int:
    """The ``layout`` of a run's Signals: FNV-1a 64 of ``",".join(outputs) + ";" +
    ",".join(inputs)`` in UTF-8 (the Rust ``hil_link::signals::layout_hash``):

    >>> layout_hash(["theta", "omega"], ["u"]) == fnv1a64(b"theta,omega;u")
    True
    >>> hex(layout_hash(["theta", "omega"], ["u"]))
    '0xb4d703729940cec4'
    >>> layout_hash([], []) == fnv1a64(b";")
    True
    >>> layout_hash(["theta", "omega"], ["u"]) != layout_hash(["omega", "theta"], ["u"])
    True
    """
    return fnv1a64((",".join(outputs) + ";" + ",".join(inputs)).encode("utf-8"))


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

