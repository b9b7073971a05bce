//! `hil bridge` as a real process between `hil controller` and a vehicle over a real wire: our own
//! `hil vehicle` (the whole rig on one machine) and an independent ArduPilot JSON physics backend
//! in Python; a paused vehicle and a killed controller.
//!
//! Every test has its own iceoryx2 domain and its own UDP port, so the tests run in parallel.

use std::net::UdpSocket;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use hil_record::runlog::{RunRow, read_file};
use serde_json::Value;

mod common;
use common::*;

/// Kills the children still running when a test fails, so nothing outlives it.
struct Children(Vec<Child>);

impl Children {
    fn take(&mut self, i: usize) -> Child {
        let c = self.0.remove(i);
        self.0.insert(i, dummy());
        c
    }
}

/// A finished child standing in for one taken out of [`Children`].
fn dummy() -> Child {
    let mut c = Command::new("true").spawn().unwrap();
    let _ = c.wait();
    c
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            if c.try_wait().ok().flatten().is_none() {
                kill9(c);
            }
        }
    }
}

fn sim_rows(dir: &Path, name: &str, args: &[&str]) -> Vec<RunRow> {
    read_file(&sim_log(dir, name, args)).unwrap()
}

fn max_position_difference(a: &[RunRow], b: &[RunRow]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            assert_eq!(p.t, q.t);
            (0..3)
                .map(|i| (p.state[i] - q.state[i]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Controller, bridge and vehicle in lockstep over UDP loopback: the vehicle's report, the
/// bridge's, and the vehicle's run log.
fn rig(
    d: &Domain,
    dir: &Path,
    flight: &[&str],
    vehicle_extra: &[&str],
) -> (Value, Value, Vec<RunRow>) {
    let port = free_udp_port();
    let log = dir.join("rig.csv");
    let listen = format!("udp-listen://127.0.0.1:{port}");
    let to = format!("udp://127.0.0.1:{port}");
    let with = |extra: &[&str]| {
        let mut a = flight.to_vec();
        a.extend(["--sync", "lockstep", "--json"]);
        a.extend(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let mut vargs = with(&["--link", &listen, "--out", log.to_str().unwrap()]);
    vargs.extend(vehicle_extra.iter().map(|s| s.to_string()));
    let mut kids = Children(vec![d.spawn("vehicle", &refs(&vargs))]);
    // These tests are about the flight: a command timeout far above any stall the loaded test
    // machine has, so that no failsafe (tested on its own below) cuts into it.
    let bridge = with(&["--link", &to, "--cmd-timeout", "5s"]);
    kids.0.push(d.spawn("bridge", &refs(&bridge)));
    kids.0.push(d.spawn("controller", &refs(&with(&[]))));
    let v = json_of(&kids.take(0).wait_with_output().unwrap(), "hil vehicle");
    let b = json_of(&kids.take(1).wait_with_output().unwrap(), "hil bridge");
    let c = json_of(&kids.take(2).wait_with_output().unwrap(), "hil controller");
    assert_eq!(c["processes"]["controller"]["rejected_samples"], 0);
    (v, b, read_file(&log).unwrap())
}

#[test]
fn the_full_rig_in_lockstep_over_mavlink_flies_the_paper_for_lqr_and_fl() {
    let dir = tempfile::tempdir().unwrap();
    for law in ["lqr", "fl"] {
        let flight = ["--law", law, "--duration", "30"];
        let d = Domain::new();
        let (v, b, rows) = rig(&d, dir.path(), &flight, &[]);
        assert_eq!(v["stable"], true, "{law}: {v}");
        assert_eq!(v["ended"], "completed");
        let final_error = v["final_position_error_m"].as_f64().unwrap();
        assert!(final_error < 0.02, "{law}: final error {final_error} m");
        // One command per state, none lost, nothing dropped on either side.
        assert_eq!(v["steps"], 30_000);
        assert_eq!(v["commands"], 30_001);
        assert_eq!(v["disarmed_commands"], 0);
        assert_eq!(b["states"], 30_001);
        assert_eq!(b["commands"], 30_001);
        assert_eq!(b["failsafe_entries"], 0);
        for side in [&v, &b] {
            let drops = &side["drops"];
            for k in [
                "malformed",
                "bad_crc",
                "other_system",
                "bad_value",
                "stale_time",
            ] {
                assert_eq!(drops[k], 0, "{law}: {k} in {side}");
            }
        }
        // The same flight as `hil sim`, up to the wire's quantization (positions in 1e-7 deg
        // ≈ 1.1 cm north, 0.75 cm east; velocities in cm/s), which the loop feeds back.
        let sim = sim_rows(dir.path(), "sim.csv", &flight);
        assert_eq!(rows.len(), sim.len());
        let diff = max_position_difference(&rows, &sim);
        assert!(diff < 0.03, "{law}: rig and sim differ by {diff} m");
        assert!(
            diff > 0.0,
            "{law}: the wire quantizes; a zero difference means no wire"
        );
        assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    }
}

#[test]
fn lqi_flies_the_full_rig_and_integrates_away_the_sag_of_a_heavier_vehicle() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("heavy.toml");
    std::fs::write(&config, "[disturbance]\nmass_scale = 1.2\n").unwrap();
    let flight = [
        "--law",
        "lqi",
        "--duration",
        "30",
        "--config",
        config.to_str().unwrap(),
    ];
    let d = Domain::new();
    let (v, b, rows) = rig(&d, dir.path(), &flight, &[]);
    assert_eq!(v["ended"], "completed", "{v}");
    assert_eq!(v["law"], "lqi");
    assert_eq!(b["commands"], 30_001);
    // lqr sags 1.96 m under this error; lqi ends within the wire's quantization.
    let final_error = v["final_position_error_m"].as_f64().unwrap();
    assert!(final_error < 0.02, "final error {final_error} m: {v}");
    let sim = sim_rows(dir.path(), "sim.csv", &flight);
    let diff = max_position_difference(&rows, &sim);
    assert!(diff < 0.03, "rig and sim differ by {diff} m");
}

#[test]
fn the_full_rig_flies_as_well_on_odometry_as_on_hil_state_quaternion() {
    let dir = tempfile::tempdir().unwrap();
    let flight = ["--law", "fl", "--duration", "12"];
    let d = Domain::new();
    let (v, _b, rows) = rig(&d, dir.path(), &flight, &["--odometry"]);
    // (12 s end while the reference still moves: `stable` needs the settled end of 30 s.)
    assert_eq!(v["ended"], "completed", "{v}");
    // ODOMETRY carries positions and velocities as f32 metres: far finer than lat/lon.
    let sim = sim_rows(dir.path(), "sim.csv", &flight);
    let diff = max_position_difference(&rows, &sim);
    assert!(diff < 1e-4, "rig and sim differ by {diff} m");
}

#[test]
fn the_vehicle_records_its_flight_as_mcap_with_the_values_of_its_csv_log() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("rig.mcap");
    let d = Domain::new();
    let (v, _b, rows) = rig(
        &d,
        dir.path(),
        &["--duration", "3"],
        &["--mcap", mcap.to_str().unwrap()],
    );
    assert_eq!(v["ended"], "completed", "{v}");
    assert!(
        v["recording"]["mcap"]["messages"].as_u64().unwrap() > 0,
        "{v}"
    );
    let m = mcap_check(&mcap, Some(&dir.path().join("rig.csv")), false);
    assert_eq!(m["cut"], Value::Null);
    assert_eq!(m["channels"]["/tf"]["schema"], "foxglove.FrameTransform");
    assert_eq!(m["counts"]["/state"], rows.len() as u64, "{}", m["counts"]);
    assert_eq!(m["one_message_per_step"], true);
    assert_eq!(m["log_time_is_sim_time"], true);
    assert_eq!(m["compared"], rows.len() as u64);
    assert_eq!(m["mismatches"], serde_json::json!([]), "{m}");
    // Lockstep: every step's round trip over the wire.
    assert_eq!(
        m["loop_fields_measured"]["latency_ns"],
        rows.len() as u64 - 1
    );
    assert_eq!(m["metadata"]["hil"]["role"], "vehicle");
}

fn python_peer(script: &str, args: &[&str]) -> Child {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/peers")
        .join(script);
    python_with(&[])
        .arg(path)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the tests' Python runs the peer")
}

#[test]
fn an_independent_ardupilot_json_backend_flies_with_our_controller_and_every_value_matches() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let port = free_udp_port();
    let (peer_log, ctl_log) = (dir.path().join("peer.jsonl"), dir.path().join("ctl.csv"));
    let listen = format!("127.0.0.1:{port}");
    let mut kids = Children(vec![python_peer(
        "ardupilot_json_physics.py",
        &[
            "--listen",
            &listen,
            "--steps",
            "30000",
            "--log",
            peer_log.to_str().unwrap(),
        ],
    )]);
    let flight = ["--law", "lqr", "--duration", "30", "--sync", "lockstep"];
    let link = format!("udp://{listen}");
    let mut bargs = flight.to_vec();
    bargs.extend(["--link", &link, "--protocol", "ardupilot-json", "--json"]);
    bargs.extend(["--cmd-timeout", "5s"]);
    kids.0.push(d.spawn("bridge", &bargs));
    let mut cargs = flight.to_vec();
    cargs.extend(["--out", ctl_log.to_str().unwrap(), "--json"]);
    kids.0.push(d.spawn("controller", &cargs));
    let b = json_of(&kids.take(1).wait_with_output().unwrap(), "hil bridge");
    json_of(&kids.take(2).wait_with_output().unwrap(), "hil controller");
    let peer = kids.take(0).wait_with_output().unwrap();
    assert!(
        peer.status.success(),
        "{}",
        String::from_utf8_lossy(&peer.stderr)
    );

    assert_eq!(b["states"], 30_000);
    assert_eq!(b["failsafe_entries"], 0);
    let seen = read_file(&ctl_log).unwrap();
    let sent: Vec<Value> = std::fs::read_to_string(&peer_log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(seen.len(), 30_000);
    assert_eq!(sent.len(), 30_000);
    let omega_max = hil_plant::Params::default().omega_max;
    let mut worst_pwm = 0.0f64;
    for (k, (s, p)) in seen.iter().zip(&sent).enumerate() {
        // JSON carries full doubles: the state the controller saw is the one sent, to the
        // rounding of one NED ↔ model sign flip (exact) and the attitude conversion.
        // The bridge keeps time in whole microseconds, as MAVLink does.
        let t = p["timestamp"].as_f64().unwrap();
        assert!((s.t - t).abs() < 1e-9, "row {k}: t {} vs {t}", s.t);
        for i in 0..12 {
            let x = p["state_sent"][i].as_f64().unwrap();
            assert!(
                (s.state[i] - x).abs() <= 1e-12,
                "row {k}, state {i}: {} vs {x}",
                s.state[i]
            );
        }
        // The servo packet answering state k is the one the peer stepped with after it.
        if let Some(next) = sent.get(k + 1) {
            for i in 0..4 {
                let pwm = next["pwm"][i].as_f64().unwrap();
                let exact = 1000.0 + 1000.0 * s.w[i] / omega_max;
                worst_pwm = worst_pwm.max((pwm - exact).abs());
            }
        }
    }
    // Whole microseconds: rounding to the nearest is at most half a step off.
    assert!(worst_pwm <= 0.5 + 1e-9, "pwm off by {worst_pwm} us");
    // It flew: the PWM quantization (Ω_max/1000) costs about a centimetre of height.
    let last = seen.last().unwrap();
    let err = ((last.state[0] - last.reference[0]).powi(2)
        + (last.state[1] - last.reference[1]).powi(2)
        + (last.state[2] - last.reference[2]).powi(2))
    .sqrt();
    assert!(err < 0.02, "final error {err} m");
}

fn signal(child: &Child, sig: i32) {
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

#[test]
fn a_paused_vehicle_makes_the_state_invalid_and_the_motors_off_and_a_resumed_one_flies_on() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let port = free_udp_port();
    let log = dir.path().join("rig.csv");
    // Free: the vehicle flies in real time, so there is a flight going on to pause.
    let flight = ["--law", "fl", "--duration", "8", "--sync", "free", "--json"];
    let (listen, to) = (
        format!("udp-listen://127.0.0.1:{port}"),
        format!("udp://127.0.0.1:{port}"),
    );
    let mut vargs = flight.to_vec();
    vargs.extend(["--link", &listen, "--out", log.to_str().unwrap()]);
    let mut kids = Children(vec![d.spawn("vehicle", &vargs)]);
    let mut bargs = flight.to_vec();
    // A command timeout above this loaded machine's scheduling hiccups (the free default, 3
    // periods, is shorter), so that the pause is the only failsafe.
    bargs.extend([
        "--link",
        &to,
        "--state-timeout",
        "50ms",
        "--cmd-timeout",
        "50ms",
    ]);
    let (bridge, bridge_events) = d.spawn_with_events("bridge", &bargs);
    kids.0.push(bridge);
    kids.0.push(d.spawn("controller", &flight));
    assert!(bridge_events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(2));
    signal(&kids.0[0], libc::SIGSTOP);
    assert!(
        bridge_events.wait_for("peer_lost", Duration::from_secs(10)),
        "the bridge did not notice the pause: {}",
        bridge_events.dump()
    );
    signal(&kids.0[0], libc::SIGCONT);
    let v = json_of(&kids.take(0).wait_with_output().unwrap(), "hil vehicle");
    let b = json_of(&kids.take(1).wait_with_output().unwrap(), "hil bridge");
    let c = json_of(&kids.take(2).wait_with_output().unwrap(), "hil controller");
    assert_eq!(b["state_timeouts"], 1, "{b}");
    assert_eq!(b["failsafe_entries"], 1, "{b}");
    assert_eq!(b["rearms"], 1, "{b}");
    // The State published invalid reached the controller, which refused to control on it.
    assert!(
        c["processes"]["controller"]["stale_states"]
            .as_u64()
            .unwrap()
            >= 1,
        "{c}"
    );
    // The motors-off command reached the vehicle when it woke, then the controller's again.
    motors_went_off_in_flight_and_came_back(&read_file(&log).unwrap());
    // A few milliseconds without thrust and the flight goes on to its end (8 s end
    // mid-trajectory, so `stable`, which needs the settled end, does not apply; how closely it
    // tracks in free real time depends on the machine's load, which a test does not assert).
    assert_eq!(v["ended"], "completed", "{v}");
    assert_eq!(v["diverged_at_s"], Value::Null, "{v}");
}

#[test]
fn a_killed_controller_turns_the_motors_off_and_a_restarted_one_rearms_the_bridge() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let port = free_udp_port();
    let log = dir.path().join("rig.csv");
    let flight = [
        "--law",
        "fl",
        "--duration",
        "12",
        "--sync",
        "free",
        "--json",
    ];
    let (listen, to) = (
        format!("udp-listen://127.0.0.1:{port}"),
        format!("udp://127.0.0.1:{port}"),
    );
    let mut vargs = flight.to_vec();
    vargs.extend(["--link", &listen, "--out", log.to_str().unwrap()]);
    let mut kids = Children(vec![d.spawn("vehicle", &vargs)]);
    let mut bargs = flight.to_vec();
    bargs.extend(["--link", &to, "--cmd-timeout", "100ms"]);
    let (bridge, events) = d.spawn_with_events("bridge", &bargs);
    kids.0.push(bridge);
    let mut first = d.spawn("controller", &flight);
    std::thread::sleep(Duration::from_secs(3));
    // A machine loaded by the rest of the test suite may stall a live controller past the
    // timeout too: count the failsafes before the kill.
    let before = events.count("failsafe_entered");
    kill9(&mut first);
    assert!(
        events.wait_for_n("failsafe_entered", before + 1, Duration::from_secs(10)),
        "the bridge did not notice the controller's death: {}",
        events.dump()
    );
    let rearms_before = events.count("rearmed");
    kids.0.push(d.spawn("controller", &flight));
    assert!(
        events.wait_for_n("rearmed", rearms_before + 1, Duration::from_secs(20)),
        "the restarted controller did not re-arm the bridge: {}",
        events.dump()
    );
    let v = json_of(&kids.take(0).wait_with_output().unwrap(), "hil vehicle");
    let b = json_of(&kids.take(1).wait_with_output().unwrap(), "hil bridge");
    json_of(
        &kids.take(2).wait_with_output().unwrap(),
        "restarted hil controller",
    );
    // Every failsafe (the kill's, and any stall of the loaded machine's) ended in a re-arm.
    let entries = b["failsafe_entries"].as_u64().unwrap();
    assert!(entries > before as u64, "{b}");
    assert_eq!(b["rearms"], entries, "{b}");
    assert!(v["disarmed_commands"].as_u64().unwrap() >= 1, "{v}");
    motors_went_off_in_flight_and_came_back(&read_file(&log).unwrap());
}

/// In the vehicle's log: the rotors turning, then stopped (a failsafe, not the disarmed start),
/// then turning again.
fn motors_went_off_in_flight_and_came_back(rows: &[RunRow]) {
    let turning = |r: &RunRow| r.w.iter().all(|w| *w > 100.0);
    let flying = rows
        .iter()
        .position(turning)
        .expect("the rotors never turned");
    let off = flying
        + rows[flying..]
            .iter()
            .position(|r| r.w == [0.0; 4])
            .expect("the motors never went off in flight");
    assert!(
        rows[off..].iter().any(turning),
        "the motors never came back"
    );
    assert!(
        turning(rows.last().unwrap()),
        "the flight did not end with the rotors turning"
    );
}

#[test]
fn a_bridge_waiting_for_its_controller_reads_its_wire_and_counts_what_came() {
    use hil_bridge::mavlink_codec::{MavlinkVehicle, VehicleConfig};
    let d = Domain::new();
    let port = free_udp_port();
    let link = format!("udp-listen://127.0.0.1:{port}");
    // No controller comes: the bridge gives up after its peer timeout, with its report.
    let bridge = d.spawn(
        "bridge",
        &["--link", &link, "--peer-timeout", "3", "--json"],
    );
    // The bridge listens once the port is taken.
    while UdpSocket::bind(format!("127.0.0.1:{port}")).is_ok() {
        std::thread::sleep(Duration::from_millis(10));
    }
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = format!("127.0.0.1:{port}");
    let garbage = 20_000u64;
    for k in 0..garbage {
        sock.send_to(b"garbage", &to).unwrap();
        if k % 200 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    // The states come once the bridge has read all the garbage the kernel queued: behind a
    // full queue they would be dropped too, and a report cannot tell "one state kept" from
    // "none came".
    while kernel_queued_bytes(port).expect("the bridge's socket") > 0 {
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
    let states = 5u64;
    for k in 0..states {
        let mut out = Vec::new();
        vehicle.encode_state(k * 1000, &[0.0; 12], &mut out);
        sock.send_to(&out, &to).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    // What the kernel could not queue for the bridge, read while its socket is still there.
    std::thread::sleep(Duration::from_millis(500));
    let lost = kernel_drops(port).expect("the bridge's socket");
    let v = json_of(&bridge.wait_with_output().unwrap(), "hil bridge");
    assert_eq!(v["ended"], "no-controller", "{v}");
    // Every datagram that reached the bridge while it waited was read there and counted (7
    // bytes of garbage skipped each, or a state); none was left to be decoded late.
    let skipped = v["drops"]["bytes_skipped"].as_u64().unwrap();
    assert_eq!(skipped % 7, 0, "{v}");
    let before = v["states_before_controller"].as_u64().unwrap();
    // The newest state is kept for a controller that never came; the others were dropped.
    assert_eq!(before, states - 1, "lost {lost}: {v}");
    assert_eq!(
        skipped / 7 + before + 1,
        garbage + states - lost,
        "lost {lost}: {v}"
    );
    assert!(skipped / 7 > garbage / 2, "lost {lost}: {v}");
    assert_eq!(v["states"], 0, "{v}");
}

#[test]
fn a_vehicle_killed_and_restarted_mid_flight_flies_again_on_the_controllers_commands() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let port = free_udp_port();
    let (first_log, second_log, ctl_log) = (
        dir.path().join("vehicle-1.csv"),
        dir.path().join("vehicle-2.csv"),
        dir.path().join("ctl.csv"),
    );
    let flight = ["--law", "lqr", "--sync", "free", "--json"];
    let (listen, to) = (
        format!("udp-listen://127.0.0.1:{port}"),
        format!("udp://127.0.0.1:{port}"),
    );
    let vehicle = |log: &Path, duration: &str| {
        let mut a = flight.to_vec();
        a.extend(["--duration", duration, "--link", &listen]);
        a.extend(["--out", log.to_str().unwrap()]);
        d.spawn_with_events("vehicle", &a)
    };
    let (v1, first_events) = vehicle(&first_log, "60");
    let mut kids = Children(vec![v1]);
    let mut bargs = flight.to_vec();
    bargs.extend(["--duration", "60", "--link", &to]);
    kids.0.push(d.spawn("bridge", &bargs));
    let mut cargs = flight.to_vec();
    cargs.extend(["--duration", "60", "--out", ctl_log.to_str().unwrap()]);
    kids.0.push(d.spawn("controller", &cargs));
    assert!(first_events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(2));
    kill9(&mut kids.0[0]);
    std::thread::sleep(Duration::from_millis(300));
    // A new vehicle on the same port: its clock starts at 0 again, the bridge's motors-off
    // for the dead one carry a later time.
    let (v2, second_events) = vehicle(&second_log, "6");
    kids.0[0] = v2;
    assert!(
        second_events.wait_for("armed", Duration::from_secs(20)),
        "the restarted vehicle never armed: {}",
        second_events.dump()
    );
    let v = json_of(
        &kids.take(0).wait_with_output().unwrap(),
        "restarted hil vehicle",
    );
    assert_eq!(v["ended"], "completed", "{v}");
    for i in [2, 1] {
        // SIGINT: the bridge and the controller end as on a user's Ctrl-C, with their logs.
        signal(&kids.0[i], libc::SIGINT);
    }
    json_of(&kids.take(2).wait_with_output().unwrap(), "hil controller");
    json_of(&kids.take(1).wait_with_output().unwrap(), "hil bridge");
    // The restarted vehicle flew its whole flight on commands: every rotor speed it applied
    // after its first second is one the controller sent (to the wire's f32 precision), and it
    // tracked the reference.
    let rows = read_file(&second_log).unwrap();
    let sent: Vec<[f64; 4]> = read_file(&ctl_log).unwrap().iter().map(|r| r.w).collect();
    let was_sent = |w: &[f64; 4]| {
        sent.iter()
            .any(|s| (0..4).all(|k| (s[k] - w[k]).abs() <= 1e-3))
    };
    let after_a_second: Vec<&RunRow> = rows.iter().filter(|r| r.t >= 1.0).collect();
    assert!(after_a_second.len() > 4000, "{} rows", after_a_second.len());
    for r in after_a_second.iter().step_by(97) {
        assert!(
            r.w.iter().all(|w| *w > 100.0),
            "t = {}: rotors {:?}",
            r.t,
            r.w
        );
        assert!(was_sent(&r.w), "t = {}: {:?} was never commanded", r.t, r.w);
    }
    let worst = rows
        .iter()
        .map(|r| {
            ((r.state[0] - r.reference[0]).powi(2)
                + (r.state[1] - r.reference[1]).powi(2)
                + (r.state[2] - r.reference[2]).powi(2))
            .sqrt()
        })
        .fold(0.0, f64::max);
    assert!(
        worst < 0.2,
        "the restarted vehicle's tracking error reached {worst} m"
    );
}
