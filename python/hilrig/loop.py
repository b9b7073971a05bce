"""The controller loop: join a run, wait for States (busy-poll or the event), answer every
requested State in lockstep and triggered (the newest one in triggered), follow the newest State
on its own clock in free mode, fill ``compute_ns``, notify, stop on ``END_OF_RUN``; the same
protocol as ``hil controller`` (docs/contract.md), with the same events and report."""

import ctypes
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from typing import Optional

from . import messages
from .link import Link
from .messages import END_OF_RUN, INVALID, REQUEST, RotorCommand, State

_CLOCK = time.CLOCK_MONOTONIC
# How long a spinning wait goes without the State before it wakes the plant once (ns): the
# contract's nudge (docs/contract.md), as hil_link::waiting::NUDGE_AFTER_NS.
NUDGE_AFTER_NS = 50_000


def now_ns() -> int:
    """CLOCK_MONOTONIC (ns): the clock of every process of the rig."""
    return time.clock_gettime_ns(_CLOCK)


@dataclass
class Settings:
    """Where and how to fly: the environment variables ``hil run --controller-cmd`` passes
    (docs/contract.md), with the defaults of ``hil controller``."""

    run_id: str = "default"
    iox2_prefix: str = "iox2_"
    iox2_root: Optional[str] = None
    sync: str = "free"
    wait: str = "hybrid"
    duration: float = 30.0
    plant_rate: float = 1000.0
    control_rate: float = 1000.0
    peer_timeout: float = 30.0
    state_timeout: Optional[float] = None
    json: bool = False
    events: Optional[str] = None
    # A model's run (``run_model``): the names of its outputs and inputs, comma-separated (or
    # sequences), in message order; None: not told.
    model_outputs: Optional[object] = None
    model_inputs: Optional[object] = None

    @classmethod
    def from_env(cls, **overrides) -> "Settings":
        e = os.environ.get
        s = cls(
            run_id=e("HIL_RUN_ID", "default"),
            iox2_prefix=e("HIL_IOX2_PREFIX", "iox2_"),
            iox2_root=e("HIL_IOX2_ROOT") or None,
            sync=e("HIL_SYNC", "free"),
            wait=e("HIL_WAIT", "hybrid"),
            duration=float(e("HIL_DURATION", "30")),
            plant_rate=float(e("HIL_PLANT_RATE", "1000")),
            control_rate=float(e("HIL_CONTROL_RATE", "1000")),
            peer_timeout=float(e("HIL_PEER_TIMEOUT", "30")),
            json=e("HIL_JSON", "0") not in ("", "0", "false", "no", "off"),
            events=e("HIL_EVENTS") or None,
            model_outputs=e("HIL_MODEL_OUTPUTS"),
            model_inputs=e("HIL_MODEL_INPUTS"),
        )
        for k, v in overrides.items():
            setattr(s, k, v)
        if s.sync not in ("lockstep", "free", "triggered"):
            raise ValueError(f"HIL_SYNC `{s.sync}`: expected lockstep, free or triggered")
        if s.wait not in ("sleep", "hybrid", "spin"):
            raise ValueError(f"HIL_WAIT `{s.wait}`: expected sleep, hybrid or spin")
        return s

    def lost_timeout(self) -> float:
        """No fresh State for this long: the plant is lost (as ``hil controller``'s)."""
        if self.state_timeout is not None:
            return self.state_timeout
        return max(0.05, 3.0 / self.control_rate)


class Events:
    """The process's events, one JSON object per line (docs/events.md), to ``HIL_EVENTS``."""

    def __init__(self, path: Optional[str]):
        self.file = open(path, "a", buffering=1) if path else None
        self.pid = os.getpid()
        self.counts: dict = {}

    def emit(self, event: str, **fields) -> None:
        if event != "status":
            self.counts[event] = self.counts.get(event, 0) + 1
        if self.file is None:
            return
        rec = {"t_ns": now_ns(), "role": "controller", "pid": self.pid, "event": event}
        rec.update(fields)
        try:
            self.file.write(json.dumps(rec) + "\n")
        except OSError:
            pass  # a supervisor that went away must not stop the flight


class PlantLost(Exception):
    pass


_MAX_POSITION = 1e4
_MAX_RATE = 1e4
_MAX_ROTOR = 1e4
_NAMES = ["x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi"]


def bad_state(s: State) -> Optional[str]:
    """Why a State is not one to control on (the checks of the Rust `State::check`), or None."""
    t, x, w = s.sim_time, s.x[:], s.omega[:]
    # The usual case at once: a sum of finite values is finite (unless it overflows, and then
    # a value is out of range anyway and the long way below names it).
    if (
        math.isfinite(t + sum(x) + sum(w))
        and t >= 0.0
        and max(map(abs, x[:6])) <= _MAX_POSITION
        and max(map(abs, x[9:])) <= _MAX_RATE
        and min(w) >= 0.0
        and max(w) <= _MAX_ROTOR
    ):
        return None
    if not math.isfinite(s.sim_time):
        return "the value `sim_time` is not finite"
    if s.sim_time < 0:
        return "the value `sim_time` is out of range"
    for i in range(12):
        v = s.x[i]
        if not math.isfinite(v):
            return f"the value `{_NAMES[i]}` is not finite"
        limit = math.inf if i in (6, 7, 8) else (_MAX_RATE if i > 8 else _MAX_POSITION)
        if abs(v) > limit:
            return f"the value `{_NAMES[i]}` is out of range"
    for i in range(4):
        w = s.omega[i]
        if not math.isfinite(w):
            return f"the value `w{i + 1}` is not finite"
        if w < 0 or w > _MAX_ROTOR:
            return f"the value `w{i + 1}` is out of range"
    return None


def _summary(values) -> dict:
    if not values:
        return {k: 0 for k in ("count", "mean", "p50", "p90", "p99", "p999", "p9999", "max")}
    v = sorted(values)
    n = len(v)

    def pct(p):
        return v[min(n - 1, max(0, math.ceil(p / 100.0 * n) - 1))]

    return {
        "count": n,
        "mean": sum(v) / n,
        "p50": pct(50),
        "p90": pct(90),
        "p99": pct(99),
        "p999": pct(99.9),
        "p9999": pct(99.99),
        "max": v[-1],
    }


class _Loop:
    """The protocol, for the quadrotor: States in, RotorCommands out. A subclass flies another
    kind of message (``model._ModelLoop``: Signals both ways) by giving ``message`` and
    ``WHAT`` and overriding ``bind``, ``bad`` and ``answer``."""

    WHAT = "State"
    # What starts a plant, for the error when none comes.
    PLANT_CMD = "hil plant"

    def __init__(self, controller, settings: Settings, link: Link, events: Events, message=State):
        self.ctl, self.s, self.link, self.ev = controller, settings, link, events
        self.cur, self.nxt = message(), message()
        self.size = ctypes.sizeof(message)
        # The events' texts once, not per sample.
        self.what_invalid = f"{self.WHAT} (marked invalid)"
        self.what_old = f"{self.WHAT} (too old)"
        self.session = (os.getpid() << 40) ^ now_ns()
        self.seq = 0
        self.plant_session = None
        self.last_seq = None
        self.rejected = self.stale = self.dropped = self.late = 0
        self.compute = []
        self.stop = False
        self.lost = False
        self.lost_count = 0
        self.last_fresh = None
        self.longest_gap = 0
        self.started = now_ns()
        self.next_status = 0
        self.last_sim_time = float("nan")
        self.notify = settings.sync != "free" and settings.wait != "spin"
        self.dt = 1.0 / settings.plant_rate
        self.bind()

    def bind(self) -> None:
        """The controller's views of ``self.cur`` (it is refilled in place)."""
        try:
            import numpy as np

            self.x = np.ctypeslib.as_array(self.cur.x)
            self.omega = np.ctypeslib.as_array(self.cur.omega)
        except ImportError:
            self.x, self.omega = self.cur.x, self.cur.omega

    # -- taking States -------------------------------------------------------------------

    def bad(self, s) -> Optional[str]:
        """Why a received message is not one to control on, or None."""
        return bad_state(s)

    def admit(self, s: State) -> bool:
        if s.flags & INVALID:
            self.stale += 1
            self.ev.emit("stale", what=self.what_invalid, total=self.stale)
            return False
        why = self.bad(s)
        if why is not None:
            self.rejected += 1
            self.ev.emit("rejected", what=self.WHAT, why=why, total=self.rejected)
            return False
        if s.session != self.plant_session:
            if self.last_seq is not None:
                self.ev.emit("peer_restarted", peer="plant")
            self.plant_session = s.session
            self.last_seq = None
        if self.last_seq is not None:
            if s.seq <= self.last_seq:
                self.stale += 1
                self.ev.emit("stale", what=self.WHAT, total=self.stale)
                return False
            self.dropped += s.seq - self.last_seq - 1
        self.last_seq = s.seq
        return True

    def take(self) -> bool:
        """The oldest admitted State waiting, into ``self.nxt``; False if none."""
        sub = self.link.subscriber
        while True:
            sample = sub.receive()
            if sample is None:
                return False
            ctypes.memmove(ctypes.addressof(self.nxt), sample.payload_ptr, self.size)
            sample.delete()
            if self.admit(self.nxt):
                return True

    def promote(self) -> None:
        ctypes.memmove(ctypes.addressof(self.cur), ctypes.addressof(self.nxt), self.size)

    def wait_state(self, timeout_s: float) -> bool:
        """Waits for one admitted State (into ``self.nxt``) by the wait strategy."""
        start = now_ns()
        deadline = start + int(timeout_s * 1e9)
        polls = 0
        wait = self.s.wait
        listener = self.link.listener
        # A spinner does not wake the plant with each command; if no State has come 50 µs on,
        # the plant may be asleep on the last one's event: wake it once (the contract's nudge).
        nudge_at = start + NUDGE_AFTER_NS if wait == "spin" and self.s.sync != "free" else None
        while True:
            if self.take():
                return True
            polls += 1
            if wait == "spin" and polls % 32:
                continue
            t = now_ns()
            if t >= deadline or self.stop:
                return False
            if nudge_at is not None and t >= nudge_at:
                self.link.notifier.notify()
                nudge_at = None
            if wait == "sleep" or (wait == "hybrid" and t - start >= 50_000):
                left = min(deadline - t, 10_000_000)
                listener.timed_wait(_duration(left))

    # -- answering -----------------------------------------------------------------------

    def answer(self, s: State, read_ns: int) -> None:
        w = self.ctl.step(s.sim_time, self.x, self.omega)
        sample = self.link.publisher.loan_uninit()
        c = RotorCommand.from_address(sample.payload_ptr)
        c.seq = self.seq
        c.session = self.session
        c.sim_time = s.sim_time
        c.flags = 0
        c._reserved = 0
        c.omega[0], c.omega[1], c.omega[2], c.omega[3] = (
            float(w[0]),
            float(w[1]),
            float(w[2]),
            float(w[3]),
        )
        c.state_seq = s.seq
        c.state_session = s.session
        c.state_publish_ns = s.publish_ns
        written = now_ns()
        c.publish_ns = written
        c.compute_ns = written - read_ns
        self.sent(sample, s, read_ns, written)

    def sent(self, sample, s, read_ns: int, written: int) -> None:
        """Sends the answer to ``s`` written into ``sample``, and counts it."""
        sample.assume_init().send()
        if self.notify:
            self.link.notifier.notify()
        self.compute.append(written - read_ns)
        self.seq += 1
        self.last_sim_time = s.sim_time

    # -- bookkeeping ---------------------------------------------------------------------

    def fresh(self, t: int) -> None:
        if self.lost:
            self.ev.emit("peer_back", peer="plant", silent_ns=t - (self.last_fresh or t))
            self.lost = False
        if self.last_fresh is not None:
            self.longest_gap = max(self.longest_gap, t - self.last_fresh)
        self.last_fresh = t

    def silence(self, t: int) -> None:
        silent = t - (self.last_fresh if self.last_fresh is not None else self.started)
        if silent > self.s.peer_timeout * 1e9:
            raise PlantLost(
                f"the plant has been silent for {silent / 1e9:.1f} s (HIL_PEER_TIMEOUT): it "
                f"stalled or died"
            )
        if self.last_fresh is not None and not self.lost and silent > self.s.lost_timeout() * 1e9:
            self.lost = True
            self.lost_count += 1
            self.ev.emit(
                "peer_lost", peer="plant", silent_ns=silent, last_step=int(self.cur.step)
            )

    def status(self, t: int) -> None:
        if t < self.next_status:
            return
        self.next_status = t + 100_000_000
        self.ev.emit(
            "status",
            sim_time=self.last_sim_time if math.isfinite(self.last_sim_time) else 0.0,
            steps=self.seq,
            overruns=0,
            late=self.late,
            longest_gap_ns=self.longest_gap,
            stale=self.stale,
            rejected=self.rejected,
            failsafe=self.lost,
            failsafe_entries=self.lost_count,
            commands_applied=0,
        )

    def done(self, s: State) -> Optional[str]:
        if s.flags & END_OF_RUN:
            return "end-of-run"
        if s.sim_time >= self.s.duration - 0.5 * self.dt:
            return "completed"
        return None

    # -- the loops -----------------------------------------------------------------------

    def wait_for_plant(self) -> bool:
        start = time.monotonic()
        while not self.link.plant_present():
            if self.stop:
                return False
            if time.monotonic() - start > self.s.peer_timeout:
                raise PlantLost(
                    f"no plant after {self.s.peer_timeout:.1f} s: nothing publishes on "
                    f"`{self.link.topics[self.link.inbox]}` (start `{self.PLANT_CMD} --run-id "
                    f"{self.s.run_id}` with the same --iox2-prefix)"
                )
            time.sleep(0.002)
        self.ev.emit("peer_found", peer="plant")
        return True

    def on_states(self) -> str:
        lockstep = self.s.sync == "lockstep"
        window = 0 if lockstep else int(self.s.lost_timeout() * 1e9)
        timeout = self.s.peer_timeout if lockstep else self.s.lost_timeout()
        while True:
            if not self.wait_state(timeout):
                if self.stop:
                    return "signal"
                t = now_ns()
                self.silence(t)
                self.status(t)
                continue
            self.promote()
            if not lockstep:
                # Triggered: the newest State there is; a requested one skipped missed its tick.
                while self.take():
                    if self.cur.flags & REQUEST:
                        if now_ns() - self.cur.publish_ns > window:
                            self.stale += 1
                            self.ev.emit("stale", what=self.what_old, total=self.stale)
                        else:
                            self.late += 1
                    self.promote()
            s = self.cur
            read = now_ns()
            self.fresh(read)
            young = window == 0 or read - s.publish_ns <= window
            if s.flags & REQUEST and young:
                self.answer(s, read)
            elif not young:
                self.stale += 1
                self.ev.emit("stale", what=self.what_old, total=self.stale)
            how = self.done(s)
            if how:
                return how
            self.status(read)

    def free(self) -> str:
        period = int(1e9 / self.s.control_rate)
        stale_ns = int(self.s.lost_timeout() * 1e9)
        answered = None
        deadline = now_ns()
        while True:
            deadline += period
            t = now_ns()
            if deadline > t:
                time.sleep((deadline - t) / 1e9)
            elif t - deadline > period:
                deadline = t  # behind by more than a tick: start again from now
            got = False
            while self.take():
                self.promote()
                got = True
            t = now_ns()
            if got:
                s = self.cur
                self.fresh(t)
                if t - s.publish_ns > stale_ns:
                    self.stale += 1
                    self.ev.emit("stale", what=self.what_old, total=self.stale)
                elif answered != (s.session, s.seq):
                    self.answer(s, t)
                    answered = (s.session, s.seq)
                how = self.done(s)
                if how:
                    return how
            else:
                if self.last_fresh is not None:
                    self.late += 1
                self.silence(t)
            self.status(t)
            if self.stop:
                return "signal"

    def report(self, ended: str) -> dict:
        return {
            "law": getattr(self.ctl, "name", type(self.ctl).__name__),
            "sync": self.s.sync,
            "language": "python",
            "processes": {
                "controller": {
                    "pid": os.getpid(),
                    "sync": self.s.sync,
                    "wait": self.s.wait,
                    "steps": self.seq,
                    "compute_ns": _summary(self.compute),
                    "late_states": self.late,
                    "stale_states": self.stale,
                    "rejected_samples": self.rejected,
                    "dropped_samples": self.dropped,
                    "peer_lost": self.lost_count,
                    "longest_gap_ns": self.longest_gap,
                    "events": self.ev.counts,
                    "ended": ended,
                    "transport": "iceoryx2",
                }
            },
        }


def _duration(ns: int):
    import iceoryx2 as iox2

    return iox2.Duration.from_nanos(max(int(ns), 1))


def run(controller, settings: Optional[Settings] = None, **link_options) -> dict:
    """Flies ``controller`` (an object with ``name`` and ``step(t, x, omega)`` returning four
    rotor speeds in rad/s) as the controller of the run ``settings`` (default: from the
    environment) until the plant ends the run, a signal comes, or the plant is lost (raised).
    ``x`` and ``omega`` are views of the State just received (numpy arrays when numpy is
    installed): copy them to keep them. Returns the report (printed as JSON when
    ``settings.json``); writes the events to ``settings.events``."""
    s = settings or Settings.from_env()
    return fly(
        s,
        lambda: Link(s, **link_options),
        lambda link, events: _Loop(controller, s, link, events),
    )


def fly(s: Settings, open_link, make_loop) -> dict:
    """The life of a controller process, whatever its messages: join (``open_link()``), run
    the loop (``make_loop(link, events)``) by the sync mode, report, leave, and say how it
    ended; a signal stops the loop."""
    events = Events(s.events)
    lp = None
    link = None
    ended, error = "error", None

    def on_signal(_sig, _frame):
        if lp is not None:
            lp.stop = True

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        link = open_link()
        lp = make_loop(link, events)
        if not lp.wait_for_plant():
            ended = "signal"
        else:
            ended = lp.free() if s.sync == "free" else lp.on_states()
        report = lp.report(ended)
        if s.json:
            print(json.dumps(report), flush=True)
        return report
    except Exception as e:
        error = str(e)
        raise
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        if link is not None:
            link.close()
        events.emit("ended", how=ended if error is None else "error", **({"error": error} if error else {}))


def main(controller, settings: Optional[Settings] = None, **link_options) -> int:
    """``run`` for a script's ``sys.exit``: 0 on success, 2 for a contract mismatch or bad
    settings (bad input), 1 when the flight failed; the error goes to stderr."""
    return exit_code(lambda: run(controller, settings, **link_options))


def exit_code(flight) -> int:
    """Runs ``flight()``: 0 on success, 2 for a contract mismatch or bad settings, 1 for a lost
    plant, the error on stderr."""
    from .contract import ContractMismatch

    try:
        flight()
        return 0
    except (ContractMismatch, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except PlantLost as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


__all__ = ["Settings", "run", "main", "now_ns", "bad_state", "messages"]
