#!/usr/bin/env python3
"""An independent physics backend for ArduPilot's SITL "JSON" interface.

Written from ArduPilot's published description (libraries/SITL/examples/JSON/readme.md and
libraries/SITL/SIM_JSON.h / SIM_JSON.cpp), not from the Rust bridge, so that the bridge is tested
against a second reading of the protocol:

* It listens on UDP (ArduPilot's default physics port is 9002) and answers each servo packet to
  the address the packet came from, which is how ArduPilot expects the physics to find it.
* A servo packet is little endian ``uint16 magic = 18458, uint16 frame_rate, uint32 frame_count,
  uint16 pwm[16]`` (40 bytes). Anything else, the 72-byte 32-channel packet (magic 29569)
  included, is ignored.
* A repeated frame_count is ignored (ArduPilot resends a packet unchanged when no state came
  back); a smaller one means ArduPilot restarted, so the vehicle is reset, as ArduPilot's own
  example backends do. Each new frame_count steps the model once by --dt (the packet's
  frame_rate is only a request and the readme lets a backend ignore it).
* The answer is one JSON object between newlines: timestamp (s, absolute physics time),
  imu.gyro (rad/s, body FRD), imu.accel_body (specific force, m/s^2, body FRD), position and
  velocity (NED, m and m/s) and attitude (roll, pitch, yaw in rad), or with --quaternion the
  quaternion [w, x, y, z] instead.

The model is a rigid-body quadrotor in our model frame: world z up, Z-Y-X Euler angles
R = Rz(psi) Ry(theta) Rx(phi), body x toward rotor 1 (+x), rotor 2 at -y, rotor 3 at -x,
rotor 4 at +y, body z up. Thrust b*W^2 along +z_body per rotor; rotors 1 and 3 spin about
+z_body so their drag turns the body about -z (-d*W^2), rotors 2 and 4 the other way. Rotor
speed W_i = clamp((pwm_i - 1000)/1000, 0, 1) * omega_max for channel i-1. The body rates are
integrated with Euler's equations and the angles with the Z-Y-X kinematics, by RK4. A flat
ground at z = 0 holds the vehicle until the thrust lifts it (ArduPilot starts on the ground).

To NED/FRD: n = x, e = -y, d = -z; roll = phi, pitch = -theta, yaw = -psi; (p, q, r) of FRD =
(wx, -wy, -wz) of our body frame. The --log lines carry the model-frame state that was sent:
[x, y, z, vx, vy, vz, phi, theta, psi, wx, wy, wz].

Usage: ardupilot_json_physics.py --listen 127.0.0.1:9002 [--steps N] [--dt 0.001]
       [--log FILE.jsonl] [--quaternion] [--no-ground] [--idle-timeout 5]
Exits with code 0 after N steps, or after --idle-timeout seconds without a servo packet.
Standard library only (Python 3.11).
"""

import argparse
import json
import math
import socket
import struct
import sys
import time

SERVO_MAGIC = 18458
SERVO_FORMAT = "<HHI16H"
SERVO_LEN = struct.calcsize(SERVO_FORMAT)  # 40

MASS = 1.0
B = 54.2e-6
L = 0.24
D = 4.1e-6
IXX = 8.1e-3
IYY = 8.1e-3
IZZ = 14.2e-3
G = 9.81
OMEGA_MAX = 300.82911258977214


def omegas(pwm):
    """Rotor speeds (rad/s) of rotors 1-4 from channels 0-3."""
    return [min(max((p - 1000.0) / 1000.0, 0.0), 1.0) * OMEGA_MAX for p in pwm[:4]]


def rotation(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi): body to world, as rows."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return [
        [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
        [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ]


def forces(w):
    """Total thrust (N) and body torques (N m) of rotor speeds w."""
    w2 = [x * x for x in w]
    thrust = B * sum(w2)
    tx = L * B * (w2[3] - w2[1])  # rotor 4 at +y lifts the +y side: positive roll
    ty = L * B * (w2[2] - w2[0])  # rotor 3 at -x lifts the tail: positive pitch (nose down)
    tz = D * (-w2[0] + w2[1] - w2[2] + w2[3])
    return thrust, (tx, ty, tz)


def derivative(s, thrust, torque):
    """d/dt of [x y z vx vy vz phi theta psi wx wy wz]."""
    _, _, _, vx, vy, vz, phi, theta, psi, wx, wy, wz = s
    r = rotation(phi, theta, psi)
    a = thrust / MASS
    ax, ay, az = r[0][2] * a, r[1][2] * a, r[2][2] * a - G
    sf, cf = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    dphi = wx + (wy * sf + wz * cf) * tt
    dtheta = wy * cf - wz * sf
    dpsi = (wy * sf + wz * cf) / ct
    tx, ty, tz = torque
    # Euler's equations: I dw/dt = tau - w x (I w).
    dwx = (tx - (IZZ - IYY) * wy * wz) / IXX
    dwy = (ty - (IXX - IZZ) * wz * wx) / IYY
    dwz = (tz - (IYY - IXX) * wx * wy) / IZZ
    return [vx, vy, vz, ax, ay, az, dphi, dtheta, dpsi, dwx, dwy, dwz]


def rk4(s, dt, thrust, torque):
    def add(a, k, h):
        return [x + h * y for x, y in zip(a, k)]

    k1 = derivative(s, thrust, torque)
    k2 = derivative(add(s, k1, dt / 2), thrust, torque)
    k3 = derivative(add(s, k2, dt / 2), thrust, torque)
    k4 = derivative(add(s, k3, dt), thrust, torque)
    return [x + dt / 6 * (a + 2 * b + 2 * c + d) for x, a, b, c, d in zip(s, k1, k2, k3, k4)]


def wrap(a):
    """Angle in [-pi, pi): Euler angles are periodic, and small numbers read best."""
    return (a + math.pi) % (2 * math.pi) - math.pi


class Quadrotor:
    def __init__(self, ground):
        self.ground = ground
        self.reset()

    def reset(self):
        self.s = [0.0] * 12
        self.steps = 0
        self.specific_force = [0.0, 0.0, G] if self.ground else [0.0, 0.0, 0.0]

    def step(self, w, dt):
        thrust, torque = forces(w)
        s = rk4(self.s, dt, thrust, torque)
        s[6], s[8] = wrap(s[6]), wrap(s[8])
        if self.ground and s[2] <= 0.0:
            # Resting on the ground: level and still. The ground carries the weight, so the
            # IMU reads g up along the (level) body z: FRD (0, 0, -g), as a real one at rest.
            s = [s[0], s[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s[8], 0.0, 0.0, 0.0]
            self.specific_force = [0.0, 0.0, G]
        else:
            # In flight the only non-gravitational force is the thrust along +z_body.
            self.specific_force = [0.0, 0.0, thrust / MASS]
        self.s = s
        self.steps += 1


def quaternion(roll, pitch, yaw):
    """(w, x, y, z) of the Z-Y-X rotation by roll, pitch, yaw, body FRD to NED (ArduPilot's
    q1..q4), taken from the rotation matrix rather than from half angles, so that it checks the
    reader's quaternion handling by another route."""
    m = rotation(roll, pitch, yaw)
    trace = m[0][0] + m[1][1] + m[2][2]
    # Divide by the largest of 4w^2, 4x^2, 4y^2, 4z^2 to stay well conditioned.
    if trace > 0.0:
        k = 2.0 * math.sqrt(1.0 + trace)
        q = [k / 4, (m[2][1] - m[1][2]) / k, (m[0][2] - m[2][0]) / k, (m[1][0] - m[0][1]) / k]
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        k = 2.0 * math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2])
        q = [(m[2][1] - m[1][2]) / k, k / 4, (m[0][1] + m[1][0]) / k, (m[0][2] + m[2][0]) / k]
    elif m[1][1] > m[2][2]:
        k = 2.0 * math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2])
        q = [(m[0][2] - m[2][0]) / k, (m[0][1] + m[1][0]) / k, k / 4, (m[1][2] + m[2][1]) / k]
    else:
        k = 2.0 * math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1])
        q = [(m[1][0] - m[0][1]) / k, (m[0][2] + m[2][0]) / k, (m[1][2] + m[2][1]) / k, k / 4]
    return q


def state_message(t, s, f_body, use_quaternion):
    x, y, z, vx, vy, vz, phi, theta, psi, wx, wy, wz = s
    msg = {
        "timestamp": t,
        "imu": {
            "gyro": [wx, -wy, -wz],
            "accel_body": [f_body[0], -f_body[1], -f_body[2]],
        },
        "position": [x, -y, -z],
        "velocity": [vx, -vy, -vz],
    }
    if use_quaternion:
        msg["quaternion"] = quaternion(phi, -theta, -psi)
    else:
        msg["attitude"] = [phi, -theta, -psi]
    return msg


def parse_listen(text):
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError("expected HOST:PORT, e.g. 127.0.0.1:9002")
    return host, int(port)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--listen", type=parse_listen, default=("127.0.0.1", 9002))
    ap.add_argument("--steps", type=int, default=0, help="stop after N steps (0: never)")
    ap.add_argument("--dt", type=float, default=0.001, help="physics step (s)")
    ap.add_argument("--log", help="write one JSON line per step to this file")
    ap.add_argument("--no-ground", action="store_true", help="no ground plane at z = 0")
    ap.add_argument("--quaternion", action="store_true",
                    help='send "quaternion" [w, x, y, z] instead of "attitude"')
    ap.add_argument("--idle-timeout", type=float, default=5.0,
                    help="exit after this many seconds without a servo packet")
    args = ap.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(args.listen)
    sock.settimeout(0.1)
    log = open(args.log, "w", encoding="utf-8") if args.log else None
    vehicle = Quadrotor(ground=not args.no_ground)
    last_frame = None
    steps = ignored = duplicates = resets = 0
    last_packet = time.monotonic()

    try:
        while args.steps <= 0 or steps < args.steps:
            if time.monotonic() - last_packet > args.idle_timeout:
                break
            try:
                data, addr = sock.recvfrom(2048)
            except socket.timeout:
                continue
            if len(data) != SERVO_LEN:
                ignored += 1
                continue
            magic, _frame_rate, frame_count, *pwm = struct.unpack(SERVO_FORMAT, data)
            if magic != SERVO_MAGIC:
                ignored += 1
                continue
            last_packet = time.monotonic()
            if last_frame is not None:
                if frame_count == last_frame:
                    duplicates += 1
                    continue
                if frame_count < last_frame:
                    resets += 1
                    vehicle.reset()
            last_frame = frame_count

            vehicle.step(omegas(pwm), args.dt)
            steps += 1
            # A product, not a running sum, so the time stamps do not drift.
            t = vehicle.steps * args.dt
            msg = state_message(t, vehicle.s, vehicle.specific_force, args.quaternion)
            sock.sendto(("\n" + json.dumps(msg, separators=(",", ":")) + "\n").encode(), addr)
            if log:
                log.write(json.dumps({
                    "frame_count": frame_count,
                    "pwm": list(pwm[:4]),
                    "state_sent": vehicle.s,
                    "timestamp": t,
                }) + "\n")
    finally:
        if log:
            log.close()
        sock.close()
    print(f"ardupilot_json_physics: {steps} steps, {duplicates} repeated frames, "
          f"{resets} resets, {ignored} other datagrams ignored", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
