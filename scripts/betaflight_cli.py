#!/usr/bin/env python3
"""Types commands into Betaflight's CLI over its TCP UART (standard library only).

    betaflight_cli.py [--host H] [--port P] [--wait S] COMMAND...

Connects (retrying for --wait seconds while the SITL starts), enters the CLI with `#`, sends each
command and waits for the prompt, and fails (exit 1, naming the command and its answer) when
Betaflight answers `###ERROR`. `save` writes eeprom.bin and reboots the SITL, which ends its
process: the connection closing is its success.

`--probe` only says whether something answers on the port (exit 0) or not (exit 3), without
entering the CLI. `--pid-running` asks over MSP (MSP_STATUS_EX, never the CLI) until Betaflight's
PID loop has run, for --wait seconds: exit 0 once it has, 4 if it never did (a SITL boot whose
scheduler never starts its gyro and PID tasks, about one boot in six here).
"""

import argparse
import socket
import struct
import sys
import time

PROMPT = b"\r\n# "


def connect(host, port, wait):
    deadline = time.monotonic() + wait
    while True:
        try:
            return socket.create_connection((host, port), timeout=2)
        except OSError as e:
            if time.monotonic() >= deadline:
                sys.exit(f"betaflight_cli: nothing answers on {host}:{port} after {wait} s: {e}")
            time.sleep(0.2)


def read_until(sock, token, timeout):
    """Bytes up to and with `token`; (bytes, closed) when the peer closed first."""
    buf = b""
    deadline = time.monotonic() + timeout
    while not buf.endswith(token):
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError(buf.decode(errors="replace"))
        sock.settimeout(left)
        try:
            chunk = sock.recv(4096)
        except socket.timeout:
            continue
        if not chunk:
            return buf, True
        buf += chunk
    return buf, False


def pid_cycle_us(sock):
    """The PID task's period from one MSP_STATUS_EX (0 until the task has run), or None."""
    sock.sendall(bytes([ord("$"), ord("M"), ord("<"), 0, 150, 150]))
    buf = b""
    deadline = time.monotonic() + 1
    while time.monotonic() < deadline:
        at = buf.find(b"$M>")
        if at >= 0 and len(buf) >= at + 5 and len(buf) >= at + 6 + buf[at + 3]:
            payload = buf[at + 5 : at + 5 + buf[at + 3]]
            return struct.unpack("<H", payload[:2])[0] if len(payload) >= 2 else None
        sock.settimeout(max(deadline - time.monotonic(), 0.01))
        try:
            chunk = sock.recv(512)
        except socket.timeout:
            continue
        except OSError:
            return None
        if not chunk:
            return None
        buf += chunk
    return None


def pid_running(host, port, wait):
    deadline = time.monotonic() + wait
    sock = connect(host, port, wait)
    while time.monotonic() < deadline:
        cycle = pid_cycle_us(sock)
        if cycle:
            return 0
        time.sleep(0.2)
    return 4


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=5761)
    ap.add_argument("--wait", type=float, default=10.0)
    ap.add_argument("--probe", action="store_true")
    ap.add_argument("--pid-running", action="store_true")
    ap.add_argument("commands", nargs="*")
    a = ap.parse_args()
    if a.probe:
        try:
            socket.create_connection((a.host, a.port), timeout=1).close()
            return 0
        except OSError:
            return 3
    if a.pid_running:
        return pid_running(a.host, a.port, a.wait)
    sock = connect(a.host, a.port, a.wait)
    # A `#` that comes while Betaflight is still starting is lost: say it again until the CLI
    # answers.
    for _ in range(20):
        sock.sendall(b"#")
        try:
            read_until(sock, PROMPT, 1)
            break
        except TimeoutError:
            continue
    else:
        sys.exit(f"betaflight_cli: no CLI prompt from {a.host}:{a.port} in 20 s")
    for cmd in a.commands:
        sock.sendall(cmd.encode() + b"\r\n")
        try:
            answer, closed = read_until(sock, PROMPT, 10)
        except TimeoutError as e:
            sys.exit(f"betaflight_cli: `{cmd}`: no prompt after it: {e}")
        text = answer.decode(errors="replace")
        if "###ERROR" in text:
            sys.exit(f"betaflight_cli: `{cmd}` refused: {text.strip()}")
        if closed:
            if cmd.split()[0] in ("save", "exit"):
                return 0
            sys.exit(f"betaflight_cli: `{cmd}`: Betaflight closed the connection: {text.strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
