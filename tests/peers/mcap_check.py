"""An independent reader of a hil recording: the `mcap` package from PyPI (not our reader).

    mcap_check.py FILE.mcap [--csv RUN.csv] [--stream]

Prints one JSON object on stdout: the channels (topic, schema name and encodings), how many
messages each has, the metadata records, whether every per-step channel has one message per
step and log time = simulated time, the events recorded, and, with --csv, how many rows of the
CSV log of the same run the /state, /reference and /command messages were compared with and
the first mismatches (exact float equality). --stream reads the file as a stream from its start
(as a file cut short by a kill has to be read), until it ends or breaks, and says where.
"""

import argparse
import csv
import json
import sys

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

PER_STEP = ["/state", "/reference", "/command", "/loop", "/tf", "/reference/pose"]
CSV_OF = {
    "/state": [("t", "t")]
    + [(k, k) for k in "x y z vx vy vz phi theta psi dphi dtheta dpsi".split()],
    "/reference": [("x", "x_ref"), ("y", "y_ref"), ("z", "z_ref"), ("psi", "psi_ref")],
    "/command": [(f"u{i}", f"u{i}") for i in range(1, 5)]
    + [(f"w{i}", f"w{i}") for i in range(1, 5)],
}


def read_all(path, stream):
    """(schemas, channels, messages, metadata, cut): everything, from the index or as a stream."""
    schemas, channels, messages, metadata, cut = {}, {}, [], {}, None
    with open(path, "rb") as f:
        if stream:
            try:
                for rec in StreamReader(f).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        messages.append(rec)
                    elif isinstance(rec, Metadata):
                        metadata[rec.name] = dict(rec.metadata)
            except (McapError, EOFError, ValueError) as e:
                # Where a file cut short by a kill (or still being written) stops.
                cut = f"{type(e).__name__}: {e}"
        else:
            reader = make_reader(f)
            summary = reader.get_summary()
            schemas = dict(summary.schemas)
            channels = dict(summary.channels)
            for _schema, _channel, message in reader.iter_messages(log_time_order=False):
                messages.append(message)
            for m in reader.iter_metadata():
                metadata[m.name] = dict(m.metadata)
    return schemas, channels, messages, metadata, cut


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mcap")
    ap.add_argument("--csv")
    ap.add_argument("--stream", action="store_true")
    a = ap.parse_args()
    schemas, channels, messages, metadata, cut = read_all(a.mcap, a.stream)
    topic_of = {cid: ch.topic for cid, ch in channels.items()}
    out = {
        "channels": {
            ch.topic: {
                "schema": schemas[ch.schema_id].name if ch.schema_id in schemas else None,
                "schema_encoding": schemas[ch.schema_id].encoding
                if ch.schema_id in schemas
                else None,
                "message_encoding": ch.message_encoding,
            }
            for ch in channels.values()
        },
        "metadata": metadata,
        "cut": cut,
    }
    by_topic = {}
    for m in messages:
        by_topic.setdefault(topic_of[m.channel_id], []).append(m)
    out["counts"] = {t: len(v) for t, v in by_topic.items()}
    decoded = {t: [json.loads(m.data) for m in v] for t, v in by_topic.items()}
    # One message per step on each per-step channel: distinct sequence numbers, the same set.
    seqs = {t: sorted(m.sequence for m in by_topic.get(t, [])) for t in PER_STEP}
    out["one_message_per_step"] = all(
        len(set(s)) == len(s) and s == seqs["/state"] for s in seqs.values()
    )
    steps = [d["step"] for d in decoded.get("/state", [])]
    out["state_steps_distinct"] = len(set(steps)) == len(steps)
    out["state_steps_first_last"] = [min(steps), max(steps)] if steps else None
    out["log_time_is_sim_time"] = all(
        m.log_time == round(d["t"] * 1e9)
        for m, d in zip(by_topic.get("/state", []), decoded.get("/state", []))
    )
    pub = [m.publish_time for m in by_topic.get("/state", [])]
    out["publish_times_increase"] = all(b >= a for a, b in zip(pub, pub[1:]))
    out["events"] = [d["event"] for d in decoded.get("/events", [])]
    out["statuses"] = len(decoded.get("/status", []))
    loops = decoded.get("/loop", [])
    out["loop_fields_measured"] = {
        k: sum(1 for d in loops if d.get(k) is not None)
        for k in ["wake_late_ns", "latency_ns", "compute_ns", "overruns"]
    }
    tf = decoded.get("/tf", [])
    out["tf_frames"] = sorted({(d["parent_frame_id"], d["child_frame_id"]) for d in tf})
    if tf:
        q = tf[-1]["rotation"]
        out["last_tf_quaternion_norm"] = sum(q[k] ** 2 for k in "xyzw") ** 0.5
    if a.csv:
        with open(a.csv, newline="") as f:
            rows = list(csv.DictReader(f))
        out["csv_rows"] = len(rows)
        ordered = {
            t: [
                d
                for _s, d in sorted(
                    zip((m.sequence for m in by_topic.get(t, [])), decoded.get(t, [])),
                    key=lambda p: p[0],
                )
            ]
            for t in CSV_OF
        }
        mismatches, compared = [], 0
        for i, row in enumerate(rows):
            if i >= len(ordered["/state"]):
                break
            compared += 1
            for topic, pairs in CSV_OF.items():
                msg = ordered[topic][i]
                for key, col in pairs:
                    if float(row[col]) != msg[key] and len(mismatches) < 5:
                        mismatches.append(
                            {"row": i, "topic": topic, "field": key, "csv": row[col], "mcap": msg[key]}
                        )
        out["compared"] = compared
        out["mismatches"] = mismatches
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
