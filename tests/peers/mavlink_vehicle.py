#!/usr/bin/env python3
"""An independent MAVLink v2 vehicle (the simulator's side of PX4-style HIL), built on pymavlink.

It plays the part that jMAVSim or Gazebo play for PX4, so that `hil bridge` (the flight
controller's side) is tested against a second reading of MAVLink: every frame it sends is packed
and every frame it reads is framed, checked and decoded by pymavlink (dialect common, MAVLink 2),
never by our Rust code.

* Link: `--listen HOST:PORT` (UDP; port 0 picks a free one) answers to the address the bridge's
  datagrams come from, so nothing is sent before the bridge's first datagram (its HEARTBEAT).
  `--pty` opens a pseudo-terminal pair (raw mode) and reads and writes its master side; the bridge
  opens the slave as a serial port (`serial:///dev/pts/N?baud=921600`); state 0 goes out from the
  start and waits in the tty queue (a frame is never cut: a new one is written only when the
  previous ones are out). The first line on stdout is the link's address (`HOST:PORT` or the
  slave's path), flushed at once.
* Lockstep (PX4's): HIL_STATE_QUATERNION (#115) at time_usec 0, sent again every 20 ms until it
  is answered (the bridge may start later), then one HIL_ACTUATOR_CONTROLS (#93) per state: the
  one whose time_usec equals the last state's answers it. Its controls[0..4] times omega_max are
  the rotor speeds of rotors 1-4 when `mode` has MAV_MODE_FLAG_SAFETY_ARMED (128), zero otherwise;
  the model steps by --dt and the next state goes out. Any other HIL_ACTUATOR_CONTROLS is counted
  and ignored: a second one for the state just answered ("repeated", the first ten kept in the
  report: `hil bridge` sends motors off with the last time stamp on its way out), an older one
  ("stale") or a newer one ("future"). A HEARTBEAT goes out once a second (MAV_TYPE_GENERIC,
  MAV_AUTOPILOT_INVALID, as a simulator that is no autopilot).
* HIL_STATE_QUATERNION fields, all as the MAVLink common dialect defines them: time_usec = k*dt in
  microseconds (the simulated time, starting at 0); attitude_quaternion [w, x, y, z] rotating body
  FRD to NED; rollspeed, pitchspeed, yawspeed (rad/s, body FRD); lat, lon (degE7) and alt (mm,
  MSL) of a flat earth around --origin with R = 6 378 137 m (north = dlat_rad*R,
  east = dlon_rad*R*cos(lat0)); vx, vy, vz (cm/s, NED); ind/true_airspeed (cm/s, |v|, no wind);
  xacc, yacc, zacc (mG, body FRD specific force: the thrust only).

The model is tests/peers/ardupilot_json_physics.py's (imported, same folder): a rigid body with
the paper's Table I parameters, body rates by Euler's equations and Z-Y-X angle kinematics, RK4,
no ground (the vehicle starts at rest, hovering at the origin, as `hil sim` does). Its state is
in our model frame, [x, y, z, vx, vy, vz, phi, theta, psi, wx, wy, wz]: world z up, body x toward
rotor 1 and y toward rotor 4. To NED/FRD: n = x, e = -y, d = -z; roll = phi, pitch = -theta,
yaw = -psi; (p, q, r) = (wx, -wy, -wz).

--log FILE.jsonl: one line per answered state, {"k", "sent": the HIL_STATE_QUATERNION's fields as
packed (decoded again from the very bytes sent, so floats are the f32 values on the wire),
"state": the model-frame state it was made from, "recv": the answering command's time_usec,
controls[0..4], mode and flags, "omega": the rotor speeds applied}. At the end one JSON object on
stdout (after the address line): steps, why it ended, messages received by type, bad CRCs and
other framing errors, the modes and flags of the answering commands, ignored commands, and
omega_max. After the last step it keeps reading (never answering) for --linger seconds, so that
what the bridge sends last is counted too.

Usage: mavlink_vehicle.py (--listen HOST:PORT | --pty) [--steps N] [--dt 0.001]
       [--log FILE.jsonl] [--idle-timeout 10] [--linger 0.5] [--sysid 1] [--compid 1]
       [--origin LAT,LON,ALT]
Exits 0 after N answered states (0: never) or after --idle-timeout seconds without an answering
command (the ending is told in "ended").
"""

import argparse
import importlib.metadata
import json
import math
import os
import select
import signal
import socket
import sys
import time
import tty

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.dont_write_bytecode = True  # no __pycache__ left in the source tree by a test run
import ardupilot_json_physics as phys  # noqa: E402

EARTH_RADIUS_M = 6_378_137.0
OMEGA_MAX = phys.OMEGA_MAX
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED  # 128
RESEND_S = 0.020
HEARTBEAT_S = 1.0


def parse_listen(text):
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError("expected HOST:PORT, e.g. 127.0.0.1:14560")
    return host, int(port)


def parse_origin(text):
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("expected LAT,LON,ALT")
    return tuple(float(p) for p in parts)


class UdpLink:
    """A bound UDP socket that answers to whoever sent it the first datagram."""

    def __init__(self, host, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.peer = None
        self.foreign = 0

    def address(self):
        host, port = self.sock.getsockname()
        return f"{host}:{port}"

    def can_send(self):
        return self.peer is not None

    def recv(self, timeout):
        ready, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        if not ready:
            return b""
        data, addr = self.sock.recvfrom(65536)
        if self.peer is None:
            self.peer = addr
        elif addr != self.peer:
            self.foreign += 1
            return b""
        return data

    def send(self, data):
        self.sock.sendto(data, self.peer)

    def flush(self):
        pass

    def close(self):
        self.sock.close()


class PtyLink:
    """The master side of a raw pseudo-terminal. The slave stays open here too, so that the
    master does not read EIO before (or after) the bridge has it open. Writes go through an
    outbox so that a full tty queue delays bytes but never cuts a frame."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.outbox = bytearray()
        self.foreign = 0

    def address(self):
        return self.path

    def can_send(self):
        # A new frame only when the previous ones are out: nobody may be reading yet.
        return not self.outbox

    def recv(self, timeout):
        want_write = [self.master] if self.outbox else []
        ready, writable, _ = select.select([self.master], want_write, [], max(timeout, 0.0))
        if writable:
            self.flush()
        if not ready:
            return b""
        try:
            return os.read(self.master, 65536)
        except BlockingIOError:
            return b""

    def send(self, data):
        self.outbox += data
        self.flush()

    def flush(self):
        while self.outbox:
            try:
                n = os.write(self.master, self.outbox)
            except BlockingIOError:
                return
            del self.outbox[:n]

    def close(self):
        os.close(self.master)
        os.close(self.slave)


class Vehicle:
    def __init__(self, args, link, log):
        self.args = args
        self.link = link
        self.log = log
        self.model = phys.Quadrotor(ground=False)
        self.lat0, self.lon0, self.alt0 = args.origin
        self.cos_lat0 = math.cos(math.radians(self.lat0))
        # Outgoing frames: packed by one MAVLink object, decoded again by another for the log.
        self.mav = mavlink2.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
        self.echo = mavlink2.MAVLink(None)
        # Incoming frames: robust parsing turns garbage and bad CRCs into BAD_DATA, counted.
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.received = {}
        self.bad_data = {}
        self.bridge = None  # (sysid, compid) of the first system heard
        self.other_system = 0
        self.stale_commands = 0
        self.repeats = 0
        self.repeated = []
        self.last_answered = None
        self.future_commands = 0
        self.disarmed_commands = 0
        self.out_of_range_controls = 0
        self.nonzero_extra_controls = 0
        self.modes = {}
        self.flags = {}
        self.bridge_heartbeat = None
        self.state_sends = 0
        self.state0_resends = 0
        self.heartbeats_sent = 0
        self.steps = 0
        self.specific_force_frd = [0.0, 0.0, 0.0]
        self.pending = None  # (time_usec, fields as packed, model state) awaiting an answer

    # --- sending ---------------------------------------------------------------------------

    def _send(self, msg):
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.link.send(buf)
        return buf

    def time_usec(self):
        return round(self.model.steps * self.args.dt * 1e6)

    def send_state(self):
        s = self.model.s
        x, y, z, vx, vy, vz, phi, theta, psi, wx, wy, wz = s
        roll, pitch, yaw = phi, -theta, -psi
        quat = phys.quaternion(roll, pitch, yaw)
        north, east, up = x, -y, z
        lat = round((self.lat0 + math.degrees(north / EARTH_RADIUS_M)) * 1e7)
        lon = round(
            (self.lon0 + math.degrees(east / (EARTH_RADIUS_M * self.cos_lat0))) * 1e7
        )
        alt = round((self.alt0 + up) * 1000.0)
        vn, ve, vd = vx, -vy, -vz
        speed = round(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0)
        acc = [round(a / phys.G * 1000.0) for a in self.specific_force_frd]
        t = self.time_usec()
        msg = self.mav.hil_state_quaternion_encode(
            t,
            quat,
            wx,
            -wy,
            -wz,
            lat,
            lon,
            alt,
            int16(round(vn * 100.0)),
            int16(round(ve * 100.0)),
            int16(round(vd * 100.0)),
            min(speed, 65535),
            min(speed, 65535),
            int16(acc[0]),
            int16(acc[1]),
            int16(acc[2]),
        )
        buf = self._send(msg)
        self.state_sends += 1
        if self.log:
            back = self.echo.decode(bytearray(buf))
            fields = {name: getattr(back, name) for name in back.get_fieldnames()}
        else:
            fields = None
        self.pending = (t, fields, list(s))

    def send_heartbeat(self):
        self._send(
            self.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GENERIC,
                mavlink2.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
            )
        )
        self.heartbeats_sent += 1

    # --- receiving -------------------------------------------------------------------------

    def feed(self, data, on_answer):
        """Parses bytes and hands each HIL_ACTUATOR_CONTROLS answering the pending state to
        `on_answer` at once, so that the messages behind it are judged against the next one."""
        msgs = self.rx.parse_buffer(data) or []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = str(m.reason)
                key = (
                    "bad_crc"
                    if "CRC" in reason
                    else "bad_prefix"
                    if "prefix" in reason
                    else "other"
                )
                self.bad_data[key] = self.bad_data.get(key, 0) + 1
                continue
            self.received[kind] = self.received.get(kind, 0) + 1
            who = (m.get_srcSystem(), m.get_srcComponent())
            if self.bridge is None:
                self.bridge = who
            elif who[0] != self.bridge[0]:
                self.other_system += 1
                continue
            if kind == "HEARTBEAT":
                self.bridge_heartbeat = {
                    "type": m.type,
                    "autopilot": m.autopilot,
                    "base_mode": m.base_mode,
                    "system_status": m.system_status,
                }
            elif kind == "HIL_ACTUATOR_CONTROLS":
                if any(c != 0.0 for c in m.controls[4:]):
                    self.nonzero_extra_controls += 1
                if self.pending is not None and m.time_usec == self.pending[0]:
                    on_answer(m)
                elif self.last_answered is not None and m.time_usec == self.last_answered:
                    # Another command for the state just answered (a bridge's motors off on
                    # its way out, say): not applied, but kept for the record.
                    self.repeats += 1
                    if len(self.repeated) < 10:
                        self.repeated.append(command_fields(m))
                elif self.pending is not None and m.time_usec > self.pending[0]:
                    self.future_commands += 1
                else:
                    self.stale_commands += 1

    def answer(self, cmd):
        """Applies the command answering the pending state, logs the pair, steps the model."""
        t, fields, state = self.pending
        self.pending = None
        self.last_answered = t
        self.modes[cmd.mode] = self.modes.get(cmd.mode, 0) + 1
        self.flags[cmd.flags] = self.flags.get(cmd.flags, 0) + 1
        armed = bool(cmd.mode & ARMED)
        controls = [float(c) for c in cmd.controls[:4]]
        if armed:
            omega = []
            for c in controls:
                if not (0.0 <= c <= 1.0):  # NaN included
                    self.out_of_range_controls += 1
                    c = min(max(c, 0.0), 1.0) if c == c else 0.0
                omega.append(c * OMEGA_MAX)
        else:
            self.disarmed_commands += 1
            omega = [0.0] * 4
        if self.log:
            self.log.write(
                json.dumps(
                    {
                        "k": self.steps,
                        "sent": fields,
                        "state": state,
                        "recv": command_fields(cmd),
                        "omega": omega,
                    }
                )
                + "\n"
            )
        thrust, _ = phys.forces(omega)
        self.model.step(omega, self.args.dt)
        # The IMU of the state after the step: the thrust the step was flown with, FRD.
        self.specific_force_frd = [0.0, 0.0, -thrust / phys.MASS]
        self.steps += 1
        assert t == cmd.time_usec

    def summary(self, ended, started):
        return {
            "peer": "mavlink_vehicle.py",
            "pymavlink": importlib.metadata.version("pymavlink"),
            "link": self.link.address(),
            "steps": self.steps,
            "ended": ended,
            "sim_time_s": self.model.steps * self.args.dt,
            "wall_time_s": time.monotonic() - started,
            "omega_max": OMEGA_MAX,
            "received": self.received,
            "bad_data": self.bad_data,
            "bad_crc": self.bad_data.get("bad_crc", 0),
            "receive_errors": self.rx.total_receive_errors,
            "bytes_received": self.rx.total_bytes_received,
            "bridge_system": list(self.bridge) if self.bridge else None,
            "bridge_heartbeat": self.bridge_heartbeat,
            "other_system": self.other_system,
            "foreign_datagrams": self.link.foreign,
            "stale_commands": self.stale_commands,
            "future_commands": self.future_commands,
            "repeated_commands": self.repeats,
            "repeated": self.repeated,
            "disarmed_commands": self.disarmed_commands,
            "out_of_range_controls": self.out_of_range_controls,
            "nonzero_extra_controls": self.nonzero_extra_controls,
            "modes": {str(k): v for k, v in sorted(self.modes.items())},
            "flags": {str(k): v for k, v in sorted(self.flags.items())},
            "states_sent": self.state_sends,
            "state0_resends": self.state0_resends,
            "heartbeats_sent": self.heartbeats_sent,
        }


def command_fields(m):
    """What the log keeps of a HIL_ACTUATOR_CONTROLS: rotors 1-4 only (the rest must be 0)."""
    return {
        "time_usec": m.time_usec,
        "controls": [float(c) for c in m.controls[:4]],
        "mode": m.mode,
        "flags": m.flags,
    }


def int16(v):
    return max(-32768, min(32767, v))


def run(args, link, log):
    v = Vehicle(args, link, log)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append("signal"))
    started = time.monotonic()
    last_answer = [started]
    next_heartbeat = 0.0
    next_resend = 0.0

    def done():
        return args.steps > 0 and v.steps >= args.steps

    def on_answer(cmd):
        v.answer(cmd)
        last_answer[0] = time.monotonic()
        if not done():
            v.send_state()

    ended = None
    while ended is None:
        now = time.monotonic()
        if stop:
            ended = "signal"
        elif done():
            ended = "steps"
        elif now - last_answer[0] > args.idle_timeout:
            ended = "idle"
        if ended:
            break
        if link.can_send():
            if now >= next_heartbeat:
                v.send_heartbeat()
                next_heartbeat = now + HEARTBEAT_S
            # State 0 again and again until it is answered: the bridge may not be there yet.
            if v.steps == 0 and now >= next_resend and link.can_send():
                if v.pending is not None:
                    v.state0_resends += 1
                v.send_state()
                next_resend = now + RESEND_S
        wake = min(next_heartbeat, next_resend) if v.steps == 0 else next_heartbeat
        timeout = min(max(wake - now, 0.0), 0.05) if link.can_send() else 0.01
        data = link.recv(timeout)
        if data:
            v.feed(data, on_answer)
    # Whatever else comes for a while (a bridge's motors off on its way out) is counted too.
    link.flush()
    until = time.monotonic() + args.linger
    while ended == "steps" and not stop and time.monotonic() < until:
        data = link.recv(until - time.monotonic())
        if data:
            v.feed(data, lambda cmd: None)
    return v.summary(ended, started)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--listen", type=parse_listen, help="UDP HOST:PORT to bind (port 0: any)")
    where.add_argument("--pty", action="store_true", help="a pseudo-terminal; prints its path")
    ap.add_argument("--steps", type=int, default=0, help="stop after N answered states (0: never)")
    ap.add_argument("--dt", type=float, default=0.001, help="model step (s)")
    ap.add_argument("--log", help="write one JSON line per answered state to this file")
    ap.add_argument(
        "--idle-timeout",
        type=float,
        default=10.0,
        help="exit after this many seconds without an answering command (from start, too)",
    )
    ap.add_argument(
        "--linger",
        type=float,
        default=0.5,
        help="after the last step, read and count (never answer) for this long (s)",
    )
    ap.add_argument("--sysid", type=int, default=1, help="our MAVLink system id")
    ap.add_argument("--compid", type=int, default=1, help="our MAVLink component id")
    ap.add_argument(
        "--origin",
        type=parse_origin,
        default=(47.397742, 8.545594, 488.0),
        help="flat-earth origin LAT,LON,ALT (deg, deg, m MSL)",
    )
    args = ap.parse_args()

    link = PtyLink() if args.pty else UdpLink(*args.listen)
    print(link.address(), flush=True)
    log = open(args.log, "w", encoding="utf-8") if args.log else None
    try:
        summary = run(args, link, log)
    finally:
        if log:
            log.close()
        link.close()
    print(json.dumps(summary), flush=True)
    print(
        f"mavlink_vehicle: {summary['steps']} steps, ended: {summary['ended']}, "
        f"received {summary['received']}, bad data {summary['bad_data']}, "
        f"{summary['stale_commands']} stale commands",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
