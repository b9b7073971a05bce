"""An independent client of the live view: the Foxglove WebSocket protocol v1 spoken with the
`websocket-client` package, as Foxglove's app speaks it (subprotocol foxglove.websocket.v1,
JSON serverInfo / advertise / subscribe, binary message data and time frames).

    foxglove_client.py ws://HOST:PORT --topics /state,/tf --seconds S [--wait S] [--stuck]

Connects (retrying for --wait seconds while the server is not up yet), subscribes to --topics
and takes messages for --seconds. With --stuck it subscribes and then never reads (a client
whose socket buffer is tiny and stays full). Prints one JSON object: the subprotocol the server
chose, its serverInfo, the channels it advertised, how many messages came per topic, the
simulated times of the /state messages, the time frames, the events and any status message.
"""

import argparse
import json
import socket
import struct
import sys
import time

import websocket

SUBPROTOCOL = "foxglove.websocket.v1"


def connect(url, wait, stuck):
    deadline = time.monotonic() + wait
    opts = [(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)] if stuck else []
    while True:
        try:
            return websocket.create_connection(
                url, subprotocols=[SUBPROTOCOL], timeout=5, sockopt=opts
            )
        except (ConnectionRefusedError, OSError, websocket.WebSocketException):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--topics", default="/state")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--wait", type=float, default=30.0)
    ap.add_argument("--stuck", action="store_true")
    a = ap.parse_args()
    ws = connect(a.url, a.wait, a.stuck)
    out = {"subprotocol": ws.subprotocol, "received": {}, "state_t": [], "time_frames": 0,
           "events": [], "statuses": []}
    server_info = json.loads(ws.recv())
    out["server_info"] = server_info
    advertise = json.loads(ws.recv())
    out["channels"] = advertise.get("channels", [])
    wanted = set(a.topics.split(","))
    subs = {}
    for i, ch in enumerate(c for c in out["channels"] if c["topic"] in wanted):
        subs[i] = ch
    ws.send(json.dumps({
        "op": "subscribe",
        "subscriptions": [{"id": i, "channelId": ch["id"]} for i, ch in subs.items()],
    }))
    if a.stuck:
        time.sleep(a.seconds)
        ws.sock.close()
        json.dump(out, sys.stdout)
        return
    started = time.monotonic()
    ws.settimeout(0.5)
    while time.monotonic() - started < a.seconds:
        try:
            opcode, data = ws.recv_data()
        except websocket.WebSocketTimeoutException:
            continue
        except websocket.WebSocketConnectionClosedException:
            out["closed_by_server"] = True
            break
        if opcode == websocket.ABNF.OPCODE_TEXT:
            msg = json.loads(data)
            if msg.get("op") == "status":
                out["statuses"].append(msg)
            continue
        if opcode == websocket.ABNF.OPCODE_CLOSE:
            out["closed_by_server"] = True
            break
        if opcode != websocket.ABNF.OPCODE_BINARY or not data:
            continue
        if data[0] == 2:
            out["time_frames"] += 1
            continue
        if data[0] != 1:
            continue
        sub, log_time = struct.unpack_from("<IQ", data, 1)
        topic = subs[sub]["topic"]
        payload = json.loads(data[13:])
        out["received"][topic] = out["received"].get(topic, 0) + 1
        if topic == "/state":
            out["state_t"].append(payload["t"])
            out.setdefault("state_log_time_matches_t", True)
            if log_time != round(payload["t"] * 1e9):
                out["state_log_time_matches_t"] = False
        elif topic == "/events":
            out["events"].append(payload["event"])
    out["elapsed_s"] = time.monotonic() - started
    ws.close()
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
