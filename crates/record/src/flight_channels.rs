//! The channels of a recorded flight, as Foxglove, PlotJuggler and any MCAP reader take them:
//! one JSON message per recorded step on each, described by a JSON Schema, so that a viewer
//! knows every field without a plugin of ours. The pose is Foxglove's own `foxglove.FrameTransform`
//! (`/tf`, frame `world` → `quadrotor`) and the reference its `foxglove.PoseInFrame`
//! (`/reference/pose`), so that the 3-D panel shows the body flying and where it should be; the
//! rest have schemas of ours (`hil.*`). The same bytes go into the MCAP file and onto the live
//! view.
//!
//! Numbers are written in their shortest round-trip form (as in the CSV log), so a reader gets
//! the very same f64; a non-finite value (a diverged flight) is `null`.
//!
//! ```
//! use hil_record::flight_channels::{Channel, Encoder, Sample};
//!
//! let mut enc = Encoder::default();
//! let mut s = Sample { step: 3, ..Sample::default() };
//! s.row.t = 0.003;
//! s.row.state[2] = 1.25;
//! let v: serde_json::Value = serde_json::from_slice(enc.encode(Channel::State, &s)).unwrap();
//! assert_eq!((v["step"].as_u64(), v["z"].as_f64()), (Some(3), Some(1.25)));
//! assert_eq!(Channel::Tf.schema_name(), "foxglove.FrameTransform");
//! ```

use std::io::Write;
use std::sync::OnceLock;

use serde_json::{Value, json};

use crate::runlog::RunRow;
use hil_link::state::STATE_NAMES;

/// What a loop's step took, as far as the process that records it knows (`None`: not measured
/// there, or not this step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepFigures {
    /// How late the loop woke for this tick (ns): paced loops.
    pub wake_late_ns: Option<u64>,
    /// Plant: State published → the command applied this step received. Controller: State
    /// published → read.
    pub latency_ns: Option<u64>,
    /// The controller's compute for the command of this step (State read → command written), as
    /// the command carries it.
    pub compute_ns: Option<u64>,
    /// Missed ticks so far (`None`: not known where the step is recorded).
    pub overruns: Option<u64>,
    /// Ticks so far that missed their sample (the plant's commands, the controller's States).
    pub late: u64,
}

/// One recorded step: the CSV row and what the other channels carry beside it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    pub row: RunRow,
    /// The plant step this state belongs to.
    pub step: u64,
    /// CLOCK_MONOTONIC when the loop recorded it (ns): the MCAP publish time.
    pub mono_ns: u64,
    /// The State's flags (`FAILSAFE`, `END_OF_RUN`, ...).
    pub flags: u32,
    /// The rotor speeds acting on the body, as the State carries them (the plant: those it
    /// applies, `row.w`; the controller: those the plant said, beside the `row.w` it commands).
    pub omega: [f64; 4],
    pub figures: StepFigures,
}

/// The channels of a recording, in the order of their ids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    State,
    Reference,
    Command,
    Loop,
    Tf,
    ReferencePose,
    Events,
    Status,
}

impl Channel {
    pub const ALL: [Channel; 8] = [
        Channel::State,
        Channel::Reference,
        Channel::Command,
        Channel::Loop,
        Channel::Tf,
        Channel::ReferencePose,
        Channel::Events,
        Channel::Status,
    ];
    /// The channels written once per recorded step.
    pub const PER_STEP: [Channel; 6] = [
        Channel::State,
        Channel::Reference,
        Channel::Command,
        Channel::Loop,
        Channel::Tf,
        Channel::ReferencePose,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn topic(self) -> &'static str {
        match self {
            Channel::State => "/state",
            Channel::Reference => "/reference",
            Channel::Command => "/command",
            Channel::Loop => "/loop",
            Channel::Tf => "/tf",
            Channel::ReferencePose => "/reference/pose",
            Channel::Events => "/events",
            Channel::Status => "/status",
        }
    }

    pub fn schema_name(self) -> &'static str {
        match self {
            Channel::State => "hil.State",
            Channel::Reference => "hil.Reference",
            Channel::Command => "hil.Command",
            Channel::Loop => "hil.LoopFigures",
            Channel::Tf => "foxglove.FrameTransform",
            Channel::ReferencePose => "foxglove.PoseInFrame",
            Channel::Events => "hil.Event",
            Channel::Status => "hil.Status",
        }
    }

    /// The JSON Schema of the channel's messages (`jsonschema` schema encoding).
    pub fn schema(self) -> &'static str {
        static SCHEMAS: OnceLock<Vec<String>> = OnceLock::new();
        &SCHEMAS.get_or_init(|| Channel::ALL.iter().map(|c| c.make_schema()).collect())
            [self.index()]
    }

    fn make_schema(self) -> String {
        let number = |d: &str| json!({"type": "number", "description": d});
        let integer = |d: &str| json!({"type": "integer", "minimum": 0, "description": d});
        let nullable =
            |d: &str| json!({"type": ["integer", "null"], "minimum": 0, "description": d});
        let t = number("simulated time (s)");
        let v = match self {
            Channel::State => {
                let mut props = serde_json::Map::new();
                props.insert("t".into(), t);
                props.insert("step".into(), integer("plant step"));
                let units = [
                    "m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad", "rad/s", "rad/s",
                    "rad/s",
                ];
                for (name, unit) in STATE_NAMES.iter().zip(units) {
                    props.insert((*name).into(), number(unit));
                }
                for i in 1..=4 {
                    props.insert(
                        format!("omega{i}"),
                        number("rotor speed acting on the body (rad/s)"),
                    );
                }
                props.insert("flags".into(), integer("State flags: 1 request, 2 end of run, 4 failsafe, 8 lockstep, 16 diverged, 32 invalid"));
                object(
                    "hil.State",
                    "The quadrotor's state (world z up, Z-Y-X Euler angles)",
                    props,
                )
            }
            Channel::Reference => object(
                "hil.Reference",
                "The reference the controller tracks",
                props(&[
                    ("t", t),
                    ("x", number("m")),
                    ("y", number("m")),
                    ("z", number("m")),
                    ("psi", number("rad")),
                ]),
            ),
            Channel::Command => object(
                "hil.Command",
                "Thrust (u1, N), roll, pitch and yaw moments (u2..u4, N·m) and rotor speeds (w1..w4, rad/s): applied to the body from t on (the plant), or commanded (the controller)",
                props(&[
                    ("t", t),
                    ("u1", number("N")),
                    ("u2", number("N·m")),
                    ("u3", number("N·m")),
                    ("u4", number("N·m")),
                    ("w1", number("rad/s")),
                    ("w2", number("rad/s")),
                    ("w3", number("rad/s")),
                    ("w4", number("rad/s")),
                ]),
            ),
            Channel::Loop => object(
                "hil.LoopFigures",
                "What the loop's step took (null: not measured by this process, or not this step)",
                props(&[
                    ("t", t),
                    ("step", integer("plant step")),
                    (
                        "wake_late_ns",
                        nullable("how late the loop woke for this tick"),
                    ),
                    (
                        "latency_ns",
                        nullable(
                            "plant: State published to the applied command received; controller: State published to read",
                        ),
                    ),
                    (
                        "compute_ns",
                        nullable("the controller's compute for this step's command"),
                    ),
                    ("overruns", nullable("missed ticks so far")),
                    ("late", integer("ticks so far that missed their sample")),
                ]),
            ),
            Channel::Tf => json!({
                "title": "foxglove.FrameTransform",
                "description": "The body's pose: frame `quadrotor` in frame `world`",
                "type": "object",
                "properties": {
                    "timestamp": time_schema(),
                    "parent_frame_id": {"type": "string"},
                    "child_frame_id": {"type": "string"},
                    "translation": vector3_schema(),
                    "rotation": quaternion_schema(),
                },
                "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
            }),
            Channel::ReferencePose => json!({
                "title": "foxglove.PoseInFrame",
                "description": "The reference pose (position and yaw) in frame `world`",
                "type": "object",
                "properties": {
                    "timestamp": time_schema(),
                    "frame_id": {"type": "string"},
                    "pose": {
                        "title": "foxglove.Pose",
                        "type": "object",
                        "properties": {"position": vector3_schema(), "orientation": quaternion_schema()},
                        "required": ["position", "orientation"],
                    },
                },
                "required": ["timestamp", "frame_id", "pose"],
            }),
            Channel::Events => json!({
                "title": "hil.Event",
                "description": "What happened in the process (docs/events.md): one record as its events output writes it",
                "type": "object",
                "properties": {
                    "t_ns": {"type": "integer", "description": "CLOCK_MONOTONIC when it happened (ns)"},
                    "role": {"type": "string"},
                    "pid": {"type": "integer"},
                    "event": {"type": "string"},
                },
                "required": ["t_ns", "role", "pid", "event"],
                "additionalProperties": true,
            }),
            Channel::Status => object(
                "hil.Status",
                "The loop's figures so far, every 100 ms (the `status` event of docs/events.md)",
                props(&[
                    ("t_ns", json!({"type": "integer"})),
                    ("role", json!({"type": "string"})),
                    ("pid", json!({"type": "integer"})),
                    ("event", json!({"type": "string"})),
                    ("sim_time", json!({"type": ["number", "null"]})),
                    ("steps", integer("loop iterations")),
                    ("overruns", integer("missed ticks")),
                    ("late", integer("ticks that missed their sample")),
                    (
                        "longest_gap_ns",
                        integer("longest time without a fresh sample"),
                    ),
                    ("stale", integer("stale samples")),
                    ("rejected", integer("refused samples")),
                    ("failsafe", json!({"type": "boolean"})),
                    (
                        "failsafe_entries",
                        integer("failsafe entries (or peer losses)"),
                    ),
                    (
                        "commands_applied",
                        integer("fresh commands applied to the body"),
                    ),
                    ("position_error_m", json!({"type": ["number", "null"]})),
                    ("z_m", json!({"type": ["number", "null"]})),
                ]),
            ),
        };
        v.to_string()
    }
}

fn props(fields: &[(&str, Value)]) -> serde_json::Map<String, Value> {
    fields
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect()
}

fn object(title: &str, description: &str, props: serde_json::Map<String, Value>) -> Value {
    let required: Vec<&String> = props.keys().collect();
    json!({
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": required,
    })
}

fn time_schema() -> Value {
    json!({
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    })
}

fn vector3_schema() -> Value {
    json!({
        "title": "foxglove.Vector3",
        "type": "object",
        "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
        "required": ["x", "y", "z"],
    })
}

fn quaternion_schema() -> Value {
    json!({
        "title": "foxglove.Quaternion",
        "type": "object",
        "properties": {
            "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"},
        },
        "required": ["x", "y", "z", "w"],
    })
}

/// Simulated time `t` (s) as the MCAP log time (ns); 0 for a time that is not one.
pub fn log_time(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

/// The quaternion (x, y, z, w) of the Z-Y-X Euler angles (φ, θ, ψ): R = Rz(ψ)·Ry(θ)·Rx(φ), the
/// body-to-world rotation of the model.
pub fn quaternion(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sr, cr) = (phi / 2.0).sin_cos();
    let (sp, cp) = (theta / 2.0).sin_cos();
    let (sy, cy) = (psi / 2.0).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

/// Writes the channels' JSON into one buffer it keeps, so that encoding allocates nothing once
/// the buffer has grown.
#[derive(Default)]
pub struct Encoder {
    buf: Vec<u8>,
    num: ryu::Buffer,
}

impl Encoder {
    /// The message of `channel` for the step `s` (a per-step channel; the event channels take
    /// [`Encoder::event`]).
    pub fn encode(&mut self, channel: Channel, s: &Sample) -> &[u8] {
        self.buf.clear();
        let r = &s.row;
        let mut o = Obj::open(&mut self.buf, &mut self.num);
        match channel {
            Channel::State => {
                o.num("t", r.t);
                o.int("step", s.step);
                for (name, v) in STATE_NAMES.iter().zip(r.state) {
                    o.num(name, v);
                }
                for (name, v) in ["omega1", "omega2", "omega3", "omega4"].iter().zip(s.omega) {
                    o.num(name, v);
                }
                o.int("flags", s.flags as u64);
            }
            Channel::Reference => {
                o.num("t", r.t);
                for (name, v) in ["x", "y", "z", "psi"].iter().zip(r.reference) {
                    o.num(name, v);
                }
            }
            Channel::Command => {
                o.num("t", r.t);
                for (name, v) in ["u1", "u2", "u3", "u4"].iter().zip(r.u) {
                    o.num(name, v);
                }
                for (name, v) in ["w1", "w2", "w3", "w4"].iter().zip(r.w) {
                    o.num(name, v);
                }
            }
            Channel::Loop => {
                let f = &s.figures;
                o.num("t", r.t);
                o.int("step", s.step);
                o.opt_int("wake_late_ns", f.wake_late_ns);
                o.opt_int("latency_ns", f.latency_ns);
                o.opt_int("compute_ns", f.compute_ns);
                o.opt_int("overruns", f.overruns);
                o.int("late", f.late);
            }
            Channel::Tf => {
                o.time("timestamp", r.t);
                o.str("parent_frame_id", "world");
                o.str("child_frame_id", "quadrotor");
                o.vector3("translation", [r.state[0], r.state[1], r.state[2]]);
                o.quaternion("rotation", quaternion(r.state[6], r.state[7], r.state[8]));
            }
            Channel::ReferencePose => {
                o.time("timestamp", r.t);
                o.str("frame_id", "world");
                o.key("pose");
                let mut p = Obj::open(o.buf, o.num);
                p.vector3("position", [r.reference[0], r.reference[1], r.reference[2]]);
                p.quaternion("orientation", quaternion(0.0, 0.0, r.reference[3]));
                p.close();
            }
            Channel::Events | Channel::Status => {}
        }
        o.close();
        &self.buf
    }

    /// The message of an event record (the line its events output has).
    pub fn event(&mut self, rec: &crate::events::EventRecord) -> &[u8] {
        self.buf.clear();
        // An event record is plain data: it always serializes.
        let _ = serde_json::to_writer(&mut self.buf, rec);
        &self.buf
    }
}

/// A JSON object being written into a buffer. Keys and string values are our own identifiers,
/// which need no escaping.
struct Obj<'a> {
    buf: &'a mut Vec<u8>,
    num: &'a mut ryu::Buffer,
    first: bool,
}

impl<'a> Obj<'a> {
    fn open(buf: &'a mut Vec<u8>, num: &'a mut ryu::Buffer) -> Self {
        buf.push(b'{');
        Obj {
            buf,
            num,
            first: true,
        }
    }

    fn close(self) {
        self.buf.push(b'}');
    }

    fn key(&mut self, k: &str) {
        if !self.first {
            self.buf.push(b',');
        }
        self.first = false;
        self.buf.push(b'"');
        self.buf.extend_from_slice(k.as_bytes());
        self.buf.extend_from_slice(b"\":");
    }

    fn num(&mut self, k: &str, v: f64) {
        self.key(k);
        if v.is_finite() {
            self.buf
                .extend_from_slice(self.num.format_finite(v).as_bytes());
        } else {
            self.buf.extend_from_slice(b"null");
        }
    }

    fn int(&mut self, k: &str, v: u64) {
        self.key(k);
        // Writing into a Vec cannot fail.
        let _ = write!(self.buf, "{v}");
    }

    fn opt_int(&mut self, k: &str, v: Option<u64>) {
        match v {
            Some(v) => self.int(k, v),
            None => {
                self.key(k);
                self.buf.extend_from_slice(b"null");
            }
        }
    }

    fn str(&mut self, k: &str, v: &str) {
        self.key(k);
        self.buf.push(b'"');
        self.buf.extend_from_slice(v.as_bytes());
        self.buf.push(b'"');
    }

    fn time(&mut self, k: &str, t: f64) {
        let ns = log_time(t);
        self.key(k);
        let _ = write!(
            self.buf,
            "{{\"sec\":{},\"nsec\":{}}}",
            ns / 1_000_000_000,
            ns % 1_000_000_000
        );
    }

    fn vector3(&mut self, k: &str, v: [f64; 3]) {
        self.key(k);
        let mut o = Obj::open(self.buf, self.num);
        o.num("x", v[0]);
        o.num("y", v[1]);
        o.num("z", v[2]);
        o.close();
    }

    fn quaternion(&mut self, k: &str, q: [f64; 4]) {
        self.key(k);
        let mut o = Obj::open(self.buf, self.num);
        o.num("x", q[0]);
        o.num("y", q[1]);
        o.num("z", q[2]);
        o.num("w", q[3]);
        o.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Sample {
        let mut s = Sample {
            step: 7,
            mono_ns: 99,
            flags: 4,
            omega: [212.5, 0.1 + 0.2, 1e-300, 5e-324],
            figures: StepFigures {
                wake_late_ns: Some(12),
                latency_ns: None,
                compute_ns: Some(800),
                overruns: Some(2),
                late: 3,
            },
            ..Sample::default()
        };
        s.row.t = 1.007;
        for (i, v) in s.row.state.iter_mut().enumerate() {
            *v = (i as f64 + 0.3).powf(-3.7) * if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        s.row.reference = [0.5, 1.0 / 3.0, 1.0, -0.0];
        s.row.u = [9.81, 1e-9, -2e-9, 0.0];
        s.row.w = [212.7, 212.8, 212.9, 213.0];
        s
    }

    #[test]
    fn every_channel_message_is_json_that_its_schema_names_and_reads_back_to_the_same_f64() {
        let s = sample();
        let mut enc = Encoder::default();
        for c in Channel::PER_STEP {
            let v: Value = serde_json::from_slice(enc.encode(c, &s)).unwrap();
            let schema: Value = serde_json::from_str(c.schema()).unwrap();
            assert_eq!(schema["title"], c.schema_name());
            for req in schema["required"].as_array().unwrap() {
                assert!(v.get(req.as_str().unwrap()).is_some(), "{c:?} lacks {req}");
            }
        }
        let v: Value = serde_json::from_slice(enc.encode(Channel::State, &s)).unwrap();
        for (name, x) in STATE_NAMES.iter().zip(s.row.state) {
            assert_eq!(v[name].as_f64().unwrap().to_bits(), x.to_bits(), "{name}");
        }
        assert_eq!(v["omega4"].as_f64().unwrap().to_bits(), 5e-324f64.to_bits());
        let v: Value = serde_json::from_slice(enc.encode(Channel::Loop, &s)).unwrap();
        assert_eq!(v["latency_ns"], Value::Null);
        assert_eq!(v["compute_ns"], 800);
        let v: Value = serde_json::from_slice(enc.encode(Channel::Tf, &s)).unwrap();
        assert_eq!(v["timestamp"]["sec"], 1);
        assert_eq!(v["timestamp"]["nsec"], 7_000_000);
    }

    #[test]
    fn a_non_finite_value_is_null() {
        let mut s = sample();
        s.row.state[2] = f64::NAN;
        s.row.state[3] = f64::INFINITY;
        let mut enc = Encoder::default();
        let v: Value = serde_json::from_slice(enc.encode(Channel::State, &s)).unwrap();
        assert_eq!((&v["z"], &v["vx"]), (&Value::Null, &Value::Null));
    }

    #[test]
    fn the_quaternion_turns_the_body_z_axis_into_the_thrust_direction_of_the_model() {
        let (phi, theta, psi) = (0.3_f64, -0.2_f64, 1.1_f64);
        let [x, y, z, w] = quaternion(phi, theta, psi);
        assert!((x * x + y * y + z * z + w * w - 1.0).abs() < 1e-15);
        // Third column of the rotation matrix of q, and of Rz(ψ)Ry(θ)Rx(φ) (the model's).
        let col = [
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        ];
        let (sf, cf) = phi.sin_cos();
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = psi.sin_cos();
        let model = [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct];
        for i in 0..3 {
            assert!((col[i] - model[i]).abs() < 1e-14, "{col:?} {model:?}");
        }
    }
}
