"""Flying any model plant (an FMU) by signal name: the Signals/v1 contract's names, checks and
controller loop, the quadrotor's protocol with Signals in place of State and RotorCommand::

    import hilrig

    class Hold:
        name = "hold"
        def step(self, t, y):              # y: the model's outputs by name, y["theta"]
            return {"u": -2.0 * y["theta"]}  # or [u0, u1, ...] in HIL_MODEL_INPUTS' order

    hilrig.main_model(Hold())

The names come from ``HIL_MODEL_OUTPUTS`` and ``HIL_MODEL_INPUTS`` (comma-separated, in the
order of the messages' ``values``; ``hil run --fmu ... --controller-cmd`` sets them), or from
``Settings.model_outputs`` / ``Settings.model_inputs``.
"""

import ctypes
import math
from collections.abc import Mapping
from typing import Optional

from .link import ModelLink
from .loop import Settings, _Loop, fly, exit_code, now_ns
from .messages import MAX_SIGNALS, SATURATED, Signals, layout_hash

_SIZE = ctypes.sizeof(Signals)


class UnknownSignal(KeyError, ValueError):
    """A name that is not one of the run's outputs. A KeyError, so that ``in`` and ``get``
    work on the view; a ValueError, so that ``main_model`` reports it as bad input."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class BadAnswer(ValueError):
    """The controller returned something that is not the run's inputs; the message names what."""


_FIELD = {"HIL_MODEL_OUTPUTS": "model_outputs", "HIL_MODEL_INPUTS": "model_inputs"}


def _split(value, variable: str) -> list:
    if value is None:
        raise ValueError(
            f"{variable} is not set: a model's controller needs its signal names, "
            f"comma-separated (`hil run --fmu MODEL.fmu --controller-cmd ...` sets it; in "
            f"Python, Settings.{_FIELD[variable]})"
        )
    if isinstance(value, str):
        names = [n.strip() for n in value.split(",")]
        names = [n for n in names if n]
    else:
        names = [str(n) for n in value]
    if not names:
        raise ValueError(
            f"{variable} is empty: a model's controller needs at least one signal name "
            f"(comma-separated)"
        )
    return names


class ModelNames:
    """The names of a run's signals: the model's ``outputs`` (what the controller reads) and
    ``inputs`` (what it writes), in message order, and their ``layout`` hash."""

    def __init__(self, outputs, inputs):
        self.outputs = tuple(_split(outputs, "HIL_MODEL_OUTPUTS"))
        self.inputs = tuple(_split(inputs, "HIL_MODEL_INPUTS"))
        told = (("HIL_MODEL_OUTPUTS", self.outputs), ("HIL_MODEL_INPUTS", self.inputs))
        for variable, names in told:
            if len(names) > MAX_SIGNALS:
                raise ValueError(
                    f"{variable} names {len(names)} signals; a Signals message holds at most "
                    f"{MAX_SIGNALS}"
                )
            for i, n in enumerate(names):
                # As the Rust SignalNames: a name must be told apart from the others, and from
                # the separators of the layout hash.
                if n in names[:i]:
                    raise ValueError(f"{variable}: the name `{n}` is there twice")
                if n == "" or "," in n or ";" in n:
                    raise ValueError(f"{variable}: the name `{n}` is empty or holds a `,` or `;`")
        self.layout = layout_hash(self.outputs, self.inputs)
        self.output_index = {n: i for i, n in enumerate(self.outputs)}
        self.input_index = {n: i for i, n in enumerate(self.inputs)}

    @classmethod
    def from_settings(cls, s: Settings) -> "ModelNames":
        return cls(s.model_outputs, s.model_inputs)

    def __repr__(self) -> str:
        return f"ModelNames(outputs={list(self.outputs)}, inputs={list(self.inputs)})"

    def answer(self, out) -> list:
        """The controller's return (a sequence in input order, or a dict by input name) as
        the list of finite floats to send; raises ``BadAnswer`` naming what is wrong."""
        names = self.inputs
        if isinstance(out, Mapping):
            unknown = [k for k in out if k not in self.input_index]
            if unknown:
                raise BadAnswer(
                    f"the controller answered the input `{unknown[0]}`, which the model does "
                    f"not have (HIL_MODEL_INPUTS: {', '.join(names)})"
                )
            try:
                values = [float(out[n]) for n in names]
            except KeyError as e:
                raise BadAnswer(
                    f"the controller's answer has no input `{e.args[0]}` "
                    f"(HIL_MODEL_INPUTS: {', '.join(names)})"
                ) from None
            except (TypeError, ValueError) as e:
                raise BadAnswer(f"the controller's answer is not numbers: {e}") from None
        else:
            try:
                n = len(out)
            except TypeError:
                raise BadAnswer(
                    f"the controller answered {type(out).__name__}, not a sequence of "
                    f"{len(names)} numbers nor a dict by input name "
                    f"(HIL_MODEL_INPUTS: {', '.join(names)})"
                ) from None
            if n != len(names):
                raise BadAnswer(
                    f"the controller answered {n} values where the model has {len(names)} "
                    f"inputs (HIL_MODEL_INPUTS: {', '.join(names)})"
                )
            try:
                values = [float(v) for v in out]
            except (TypeError, ValueError) as e:
                raise BadAnswer(f"the controller's answer is not numbers: {e}") from None
        # The usual case at once: a sum of finite values is finite, or it overflowed.
        if not math.isfinite(sum(values)):
            for name, v in zip(names, values):
                if not math.isfinite(v):
                    raise BadAnswer(f"the controller's input `{name}` is {v}, not a finite number")
        return values


class SignalView(Mapping):
    """The model's outputs of the Signals just received, read-only, by name (``y["theta"]``,
    ``"theta" in y``, ``y.get(...)``, ``dict(y)``). It reads the message in place: copy what
    you keep past ``step``."""

    __slots__ = ("_names", "_index", "_values")

    def __init__(self, names: ModelNames, values):
        self._names, self._index, self._values = names.outputs, names.output_index, values

    def __getitem__(self, name: str) -> float:
        try:
            return self._values[self._index[name]]
        except KeyError:
            raise UnknownSignal(
                f"the model has no output `{name}` (HIL_MODEL_OUTPUTS: {', '.join(self._names)})"
            ) from None

    def __iter__(self):
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def tolist(self) -> list:
        """The values in output order, a copy."""
        return self._values[: len(self._names)]

    def __repr__(self) -> str:
        return f"SignalView({dict(self)})"


def bad_signals(s: Signals, names: ModelNames) -> Optional[str]:
    """Why a received Signals is not one to control on (the checks of the Rust
    ``Signals::check``, in its order), or None."""
    n = len(names.outputs)
    if s.layout != names.layout:
        return (
            f"Signals of other names: layout {s.layout:#018x}, where this run's names "
            f"(HIL_MODEL_OUTPUTS; HIL_MODEL_INPUTS) hash to {names.layout:#018x}"
        )
    if s.count != n or s.count > MAX_SIGNALS:
        return f"Signals with {s.count} values where this run has {n} outputs"
    t = s.sim_time
    values = s.values[:n]
    if math.isfinite(t + sum(values)) and t >= 0.0:
        return None
    if not math.isfinite(t):
        return "the value `sim_time` is not finite"
    if t < 0.0:
        return "the value `sim_time` is out of range"
    for name, v in zip(names.outputs, values):
        if not math.isfinite(v):
            return f"the output `{name}` is not finite"
    return None  # finite values whose sum overflowed


class _ModelLoop(_Loop):
    """The quadrotor's loop (``loop._Loop``) with Signals both ways: its own checks and
    answer, the protocol, events and report unchanged."""

    WHAT = "Signals"
    PLANT_CMD = "hil plant --fmu MODEL.fmu"

    def __init__(self, controller, settings: Settings, link, events, names: ModelNames):
        self.names = names
        self.n_in = len(names.inputs)
        super().__init__(controller, settings, link, events, message=Signals)

    def bind(self) -> None:
        self.y = SignalView(self.names, self.cur.values)

    def bad(self, s) -> Optional[str]:
        return bad_signals(s, self.names)

    def answer(self, s: Signals, read_ns: int) -> None:
        # The inputs checked before the loan: a bad answer publishes nothing.
        values = self.names.answer(self.ctl.step(s.sim_time, self.y))
        flags = SATURATED if getattr(self.ctl, "saturated", False) else 0
        sample = self.link.publisher.loan_uninit()
        # A loan is uninitialized memory: zero it all (values[count..] must be 0).
        ctypes.memset(sample.payload_ptr, 0, _SIZE)
        c = Signals.from_address(sample.payload_ptr)
        c.seq = self.seq
        c.session = self.session
        c.step = s.step
        c.sim_time = s.sim_time
        c.flags = flags
        c.count = self.n_in
        c.layout = self.names.layout
        c.answer_seq = s.seq
        c.answer_session = s.session
        c.answer_publish_ns = s.publish_ns
        c.values[: self.n_in] = values
        written = now_ns()
        c.publish_ns = written
        c.compute_ns = written - read_ns
        self.sent(sample, s, read_ns, written)


def run_model(controller, settings: Optional[Settings] = None, **link_options) -> dict:
    """Flies ``controller`` as the controller of a model's run: an object with ``name`` and
    ``step(t, y)``, ``y`` the model's outputs by name (a read-only ``SignalView`` of the
    Signals just received), returning the inputs as a sequence of floats in
    ``HIL_MODEL_INPUTS``' order or a dict by input name; a ``saturated`` attribute that is true
    after ``step`` sets SATURATED in that answer. The protocol, events, report and ends are
    those of ``run``. ``link_options`` go to ``ModelLink`` (``mirror``, ``check_mirrors``)."""
    s = settings or Settings.from_env()
    names = []

    def open_link():
        # The names before joining: a run of unknown names is not joined at all.
        names.append(ModelNames.from_settings(s))
        return ModelLink(s, **link_options)

    return fly(
        s,
        open_link,
        lambda link, events: _ModelLoop(controller, s, link, events, names[0]),
    )


def main_model(controller, settings: Optional[Settings] = None, **link_options) -> int:
    """``run_model`` for a script's ``sys.exit``: 0 on success, 2 for a contract mismatch, bad
    settings or names, or an answer that is not the model's inputs (bad input), 1 when the
    flight failed; the error goes to stderr."""
    return exit_code(lambda: run_model(controller, settings, **link_options))


__all__ = [
    "BadAnswer",
    "ModelNames",
    "SignalView",
    "UnknownSignal",
    "bad_signals",
    "main_model",
    "run_model",
]
