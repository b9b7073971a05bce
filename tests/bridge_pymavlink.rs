//! `hil bridge` against an independent MAVLink implementation: a pymavlink vehicle
//! (tests/peers/mavlink_vehicle.py, from PyPI through tests/requirements.txt) answers each
//! HIL_ACTUATOR_CONTROLS with a HIL_STATE_QUATERNION from its own model, over UDP and over a
//! pseudo-terminal. The controller's own log (`hil controller --out`) is checked against the
//! peer's: the controls the peer received against the rotor speeds the controller commanded, and
//! the state the controller saw against the one the peer sent, to the wire's quantization.
//!
//! Every test has its own iceoryx2 domain and its own link, so the tests run in parallel; every
//! wait is bounded, and a failing test kills the processes it started.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hil_record::runlog::{RunRow, read_file};
use serde_json::Value;

mod common;
use common::*;

/// The bound on every wait for a process: far beyond what a loaded 2-core machine needs, so a
/// hang fails the test instead of holding the suite.
const LIMIT: Duration = Duration::from_secs(300);

/// The peer's (and `hil bridge`'s default) flat-earth origin and radius.
const LAT0_DEG: f64 = 47.397742;
const LON0_DEG: f64 = 8.545594;
const ALT0_M: f64 = 488.0;
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// A child process whose stdout lines and stderr are read by threads, killed if still running
/// when dropped (a failing test leaves nothing behind).
struct Proc {
    name: &'static str,
    child: Child,
    lines: Receiver<String>,
    stderr: Arc<Mutex<String>>,
}

impl Proc {
    fn new(name: &'static str, mut child: Child) -> Self {
        let stderr = watch(&mut child);
        let out = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            name,
            child,
            lines,
            stderr,
        }
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// The next stdout line, within `limit`.
    fn line(&mut self, limit: Duration) -> String {
        match self.lines.recv_timeout(limit) {
            Ok(l) => l,
            Err(e) => {
                kill9(&mut self.child);
                panic!(
                    "{}: no line on stdout ({e:?}); stderr:\n{}",
                    self.name,
                    self.stderr()
                )
            }
        }
    }

    /// Waits for the exit within `limit` (else kills and fails) and returns the rest of stdout.
    fn finish(&mut self, limit: Duration) -> (ExitStatus, String) {
        let start = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if start.elapsed() > limit {
                kill9(&mut self.child);
                panic!(
                    "{}: still running after {limit:?}; stderr:\n{}",
                    self.name,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut rest = Vec::new();
        loop {
            match self.lines.recv_timeout(Duration::from_secs(10)) {
                Ok(l) => rest.push(l),
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => panic!("{}: stdout still open", self.name),
            }
        }
        (status, rest.join("\n"))
    }

    /// Exits with success within `limit`; its stdout after what was read, as JSON.
    fn json(&mut self, limit: Duration) -> Value {
        let (status, out) = self.finish(limit);
        assert!(
            status.success(),
            "{} failed ({status}); stderr:\n{}",
            self.name,
            self.stderr()
        );
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{}: {e}: {out}", self.name))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            kill9(&mut self.child);
        }
    }
}

fn peer(args: &[&str]) -> Proc {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/mavlink_vehicle.py");
    let child = python_with(&["pymavlink"])
        .arg(script)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the tests' Python runs the peer");
    Proc::new("mavlink_vehicle.py", child)
}

#[derive(Clone, Copy)]
enum Link {
    Udp,
    Pty,
}

/// The largest differences seen over a flight, for the assertions and the record.
#[derive(Debug, Default)]
struct Worst {
    /// |controls·Ω_max − w| (rad/s) and |controls − f32(w/Ω_max)| (f32 ulps).
    control: f64,
    control_ulps: f64,
    /// Controller's state − peer's model state, per component.
    state: [f64; 12],
    /// Controller's position/velocity − the wire's fields decoded by the flat earth.
    wire_position: f64,
    wire_velocity: f64,
    /// ‖p_peer − p_sim‖ against `hil sim` on the same law and reference.
    versus_sim: f64,
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Equal but for serde_json's float parsing, which is best effort without its
/// `float_roundtrip` feature (a few f64 ulps at most); the CSV is read exactly.
fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(b.abs())
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// `hil sim` on the same flight: the reference the peer's trajectory is compared with.
fn sim(dir: &Path, duration: &str) -> Vec<RunRow> {
    let out = dir.join("sim.csv");
    let child = Command::new(HIL)
        .args(["sim", "--duration", duration, "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (status, _) = Proc::new("hil sim", child).finish(LIMIT);
    assert!(status.success());
    read_file(&out).unwrap()
}

/// Peer, `hil bridge` and `hil controller` in lockstep for `duration` seconds at 1 kHz; checks
/// every step and returns the largest differences.
fn fly(link: Link, duration: &str) -> Worst {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let steps = (duration.parse::<f64>().unwrap() * 1000.0).round() as usize + 1;
    let (peer_log, ctl_log) = (dir.path().join("peer.jsonl"), dir.path().join("ctl.csv"));
    let steps_arg = steps.to_string();
    let mut pargs = vec![
        "--steps",
        &steps_arg,
        "--log",
        peer_log.to_str().unwrap(),
        "--idle-timeout",
        "120",
    ];
    match link {
        Link::Udp => pargs.extend(["--listen", "127.0.0.1:0"]),
        Link::Pty => pargs.push("--pty"),
    }
    // The peer binds first and tells where: a port it picked, or its pseudo-terminal.
    let mut vehicle = peer(&pargs);
    let at = vehicle.line(Duration::from_secs(60));
    let url = match link {
        Link::Udp => format!("udp://{at}"),
        Link::Pty => format!("serial://{at}?baud=921600"),
    };
    let flight = ["--law", "lqr", "--duration", duration, "--sync", "lockstep"];
    let mut bargs = flight.to_vec();
    // Lockstep has no deadline: the bridge's wall-clock watchdogs (100 ms by default) are set
    // far out, so that a loaded machine slows the flight down without changing it.
    bargs.extend([
        "--link",
        &url,
        "--cmd-timeout",
        "30s",
        "--state-timeout",
        "30s",
        "--json",
    ]);
    let mut bridge = Proc::new("hil bridge", d.spawn("bridge", &bargs));
    let mut cargs = flight.to_vec();
    cargs.extend(["--out", ctl_log.to_str().unwrap(), "--json"]);
    let mut controller = Proc::new("hil controller", d.spawn("controller", &cargs));

    let p = vehicle.json(LIMIT);
    let b = bridge.json(LIMIT);
    let c = controller.json(LIMIT);

    // Every state answered once, every frame good, on both sides.
    assert_eq!(p["ended"], "steps", "{p}");
    assert_eq!(p["steps"], steps);
    // One answer per state; at most the bridge's motors off on its way out besides, for the
    // last state's time stamp.
    let answers_and_repeats = f(&p["received"]["HIL_ACTUATOR_CONTROLS"]);
    assert_eq!(
        answers_and_repeats,
        steps as f64 + f(&p["repeated_commands"]),
        "{p}"
    );
    assert!(f(&p["repeated_commands"]) <= 1.0, "{p}");
    for r in p["repeated"].as_array().unwrap() {
        assert_eq!(r["time_usec"], (steps as u64 - 1) * 1000, "{p}");
        assert_eq!(r["mode"], 32, "disarmed, HIL enabled: {p}");
        assert_eq!(
            r["controls"],
            serde_json::json!([0.0, 0.0, 0.0, 0.0]),
            "{p}"
        );
    }
    assert!(f(&p["received"]["HEARTBEAT"]) >= 1.0, "{p}");
    assert_eq!(p["bad_data"], serde_json::json!({}), "{p}");
    assert_eq!(p["receive_errors"], 0);
    for k in [
        "other_system",
        "foreign_datagrams",
        "stale_commands",
        "future_commands",
        "disarmed_commands",
        "out_of_range_controls",
        "nonzero_extra_controls",
    ] {
        assert_eq!(p[k], 0, "peer {k}: {p}");
    }
    // PX4's conventions: armed with HIL enabled, lockstep flag; a quadrotor's heartbeat.
    assert_eq!(p["modes"], serde_json::json!({ "160": steps }), "{p}");
    assert_eq!(p["flags"], serde_json::json!({ "1": steps }), "{p}");
    assert_eq!(p["bridge_heartbeat"]["type"], 2, "MAV_TYPE_QUADROTOR: {p}");
    assert_eq!(
        p["bridge_heartbeat"]["base_mode"].as_u64().unwrap() & 128,
        128
    );
    assert_eq!(b["states"], steps, "{b}");
    assert_eq!(b["commands"], steps, "{b}");
    assert_eq!(b["ended"], "duration", "{b}");
    assert_eq!(b["failsafe_entries"], 0, "{b}");
    assert_eq!(b["state_timeouts"], 0, "{b}");
    assert_eq!(b["rejected_commands"], 0, "{b}");
    assert_eq!(b["stale_commands"], 0, "{b}");
    for k in [
        "malformed",
        "bad_crc",
        "other_system",
        "bad_value",
        "too_long",
    ] {
        assert_eq!(b["drops"][k], 0, "bridge drops.{k}: {b}");
    }
    assert_eq!(b["drops"]["bytes_skipped"], 0, "{b}");
    // What the bridge does not use is our HEARTBEATs; what it drops as old is state 0 sent
    // again before it was answered (over the pty those wait in the tty queue).
    assert!(
        f(&b["drops"]["unused"]) <= f(&p["heartbeats_sent"]),
        "{b} {p}"
    );
    assert!(
        f(&b["drops"]["stale_time"]) <= f(&p["state0_resends"]),
        "{b} {p}"
    );
    assert_eq!(c["log_rows"], steps, "{c}");
    let ctl = &c["processes"]["controller"];
    assert_eq!(ctl["rejected_samples"], 0, "{c}");
    assert_eq!(ctl["dropped_log_rows"], 0, "{c}");

    let omega_max = hil_plant::Params::default().omega_max;
    assert!(
        same(f(&p["omega_max"]), omega_max),
        "the peer flies our Table I rotor limit: {p}"
    );
    let seen = read_file(&ctl_log).unwrap();
    let sent: Vec<Value> = std::fs::read_to_string(&peer_log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(seen.len(), steps, "one controller row per state");
    assert_eq!(sent.len(), steps, "one peer line per state");

    // Bounds, from the wire's types: half a unit of the last place where the peer rounds to an
    // integer (lat/lon 1e-7 deg, alt 1 mm, velocities 1 cm/s), f32 rounding for the rest.
    let lat_q = EARTH_RADIUS_M * 1e-7f64.to_radians(); // one 1e-7 degree of latitude, m
    let cos_lat0 = LAT0_DEG.to_radians().cos();
    let position_bound = [
        lat_q / 2.0 + 1e-8,
        lat_q * cos_lat0 / 2.0 + 1e-8,
        0.0005 + 1e-8,
    ];
    let half_ulp = 2f64.powi(-24); // relative rounding of f64 → f32, round to nearest
    let mut w = Worst::default();
    for (k, (s, p)) in seen.iter().zip(&sent).enumerate() {
        let t_usec = k as u64 * 1000;
        assert_eq!(p["k"], k);
        assert_eq!(p["sent"]["time_usec"], t_usec, "row {k}");
        assert_eq!(
            p["recv"]["time_usec"], t_usec,
            "row {k}: the answer to its state"
        );
        assert_eq!(
            (s.t * 1e6).round() as u64,
            t_usec,
            "row {k}: t = time_usec/1e6"
        );
        assert_eq!(s.t, t_usec as f64 / 1e6, "row {k}");
        assert_eq!(p["recv"]["mode"], 160, "row {k}");
        assert_eq!(p["recv"]["flags"], 1, "row {k}");

        // controls[i] = f32(Ω_i/Ω_max): within one f32 ulp of [0.5, 1) (2^-24) of the exact
        // quotient, so within 2^-24·Ω_max ≈ 1.8e-5 rad/s of the commanded speed once scaled.
        for i in 0..4 {
            let got = f(&p["recv"]["controls"][i]);
            let err = (got * omega_max - s.w[i]).abs();
            assert!(
                err <= 2f64.powi(-24) * omega_max,
                "row {k}, rotor {}: controls {got} · Ω_max vs commanded {} ({err} rad/s)",
                i + 1,
                s.w[i]
            );
            w.control = w.control.max(err);
            let exact = (s.w[i] / omega_max) as f32 as f64;
            w.control_ulps = w.control_ulps.max((got - exact).abs() / 2f64.powi(-24));
            assert!(
                same(f(&p["omega"][i]), got * omega_max),
                "row {k}: applied as received"
            );
        }

        // The state the controller saw is the peer's, to the wire's resolution: positions to
        // half a unit of 1e-7 degree (north 5.6 mm, east 3.8 mm) and of 1 mm (altitude), the
        // velocities to half a cm/s, the quaternion and the rates to f32.
        let x: Vec<f64> = (0..12).map(|i| f(&p["state"][i])).collect();
        for i in 0..12 {
            let err = if (6..9).contains(&i) {
                wrap(s.state[i] - x[i]).abs()
            } else {
                (s.state[i] - x[i]).abs()
            };
            let bound = match i {
                0..=2 => position_bound[i],
                3..=5 => 0.005 + 1e-12,
                // Each f32 quaternion component is within 2^-24 of the exact one, which moves the
                // attitude by at most about 2·‖δq‖ ≈ 2.4e-7 rad at any attitude.
                6..=8 => 1e-6,
                _ => half_ulp * x[i].abs() + 1e-38,
            };
            assert!(
                err <= bound,
                "row {k}, state {i}: controller saw {}, peer had {} ({err} > {bound})",
                s.state[i],
                x[i]
            );
            w.state[i] = w.state[i].max(err);
        }

        // And it is the wire's fields decoded by the flat earth: exact up to f64 rounding.
        let q = &p["sent"];
        let north = (f(&q["lat"]) * 1e-7 - LAT0_DEG).to_radians() * EARTH_RADIUS_M;
        let east = (f(&q["lon"]) * 1e-7 - LON0_DEG).to_radians() * EARTH_RADIUS_M * cos_lat0;
        let up = f(&q["alt"]) * 1e-3 - ALT0_M;
        for (i, v) in [north, -east, up].into_iter().enumerate() {
            let err = (s.state[i] - v).abs();
            assert!(
                err <= 1e-6,
                "row {k}, position {i}: {} vs wire {v}",
                s.state[i]
            );
            w.wire_position = w.wire_position.max(err);
        }
        let vel = [
            f(&q["vx"]) / 100.0,
            -f(&q["vy"]) / 100.0,
            -f(&q["vz"]) / 100.0,
        ];
        for (i, v) in vel.into_iter().enumerate() {
            let err = (s.state[3 + i] - v).abs();
            assert!(
                err <= 1e-12,
                "row {k}, velocity {i}: {} vs wire {v}",
                s.state[3 + i]
            );
            w.wire_velocity = w.wire_velocity.max(err);
        }
        let rates = [f(&q["rollspeed"]), -f(&q["pitchspeed"]), -f(&q["yawspeed"])];
        for (i, v) in rates.into_iter().enumerate() {
            assert!(
                same(s.state[9 + i], v),
                "row {k}, rate {i}: {} is not the f32 on the wire {v}",
                s.state[9 + i]
            );
        }
    }

    // It flew the paper's reference as `hil sim` does: the peer's model is not ours (body rates
    // by Euler's equations) and the controller sees quantized states, yet the two trajectories
    // stay within millimetres of each other (2.9 mm measured over 10 s).
    let reference = sim(dir.path(), duration);
    assert_eq!(reference.len(), steps);
    for (k, (r, p)) in reference.iter().zip(&sent).enumerate() {
        let d = (0..3)
            .map(|i| (r.state[i] - f(&p["state"][i])).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 0.01, "row {k}: {d} m from hil sim");
        w.versus_sim = w.versus_sim.max(d);
    }
    let last = seen.last().unwrap();
    let tracking = (0..3)
        .map(|i| (last.state[i] - last.reference[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    let sim_tracking = (0..3)
        .map(|i| (reference[steps - 1].state[i] - reference[steps - 1].reference[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        (tracking - sim_tracking).abs() < 0.01,
        "final error {tracking} m, hil sim's {sim_tracking} m"
    );
    eprintln!("{w:?}");
    w
}

#[test]
fn a_pymavlink_vehicle_over_udp_flies_with_our_controller_and_every_value_matches() {
    let w = fly(Link::Udp, "10");
    // The controller commanded what the peer applied, to f32: one rounding, at most half an
    // ulp of the quotient (a bridge that rounded twice or in f32 arithmetic would show more).
    assert!(w.control_ulps <= 0.5, "{w:?}");
}

#[test]
fn a_pymavlink_vehicle_over_a_pseudo_terminal_flies_the_same_way() {
    let w = fly(Link::Pty, "3");
    assert!(w.control_ulps <= 0.5, "{w:?}");
}
