//! Kills and what they leave: every `kill -9` of the controller, the plant and the bridge is
//! detected, survived and cleaned up; the run log is complete after SIGINT and after the
//! controller's death, and loses at most its last flush after the plant's own.

use std::path::{Path, PathBuf};
use std::time::Duration;

use hil_record::log_writer::{EndRecord, end_record_path};
use hil_record::runlog::read_file;
use serde_json::Value;

mod common;
use common::*;

fn soak(d: &Domain, dir: &Path, args: &[&str]) -> Value {
    let mut a = args.to_vec();
    let out = dir.display().to_string();
    a.extend(["--out-dir", &out, "--json"]);
    json_of(&d.hil("soak", &a).output().unwrap(), "hil soak")
}

fn end_record(log: &Path) -> EndRecord {
    let text = std::fs::read_to_string(end_record_path(log))
        .unwrap_or_else(|e| panic!("no end record next to {}: {e}", log.display()));
    serde_json::from_str(&text).unwrap()
}

fn assert_every_kill_survived(v: &Value, kills: u64) {
    assert_eq!(v["kills_tried"], kills, "{v}");
    assert_eq!(v["kills_detected"], kills, "{v}");
    assert_eq!(v["kills_recovered"], kills, "{v}");
    // Each restarted process found the dead one's iceoryx2 files and removed them: the domain
    // holds exactly what a running rig holds after every kill, and nothing once all have ended.
    let running = v["iceoryx2_files_running"].as_u64().unwrap();
    assert!(running > 0);
    for k in v["kills"].as_array().unwrap() {
        assert_eq!(k["iceoryx2_files"], running, "{k}");
    }
    assert_eq!(v["iceoryx2_files_after"], 0, "{v}");
}

#[test]
fn every_kill_of_the_controller_the_plant_and_the_bridge_is_detected_survived_and_cleaned_up() {
    let (plant_dir, bridge_dir) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (dp, db) = (Domain::new(), Domain::new());
    let port = {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        s.local_addr().unwrap().port().to_string()
    };
    // The two rigs side by side, each in its own domain: 20 kills of the controller and 20 of
    // the plant in turn; and the bridge, the vehicle and the controller of the bridge rig, 7
    // kills each. Recovered means flying again, judged from the integrator's flight.
    let (plant_rig, bridge_rig) = std::thread::scope(|s| {
        let a = s.spawn(|| {
            soak(
                &dp,
                plant_dir.path(),
                &["--kills", "40", "--kill-every", "1", "--seed", "7"],
            )
        });
        let b = s.spawn(|| {
            soak(
                &db,
                bridge_dir.path(),
                &[
                    "--rig",
                    "bridge",
                    "--victims",
                    "bridge,vehicle,controller",
                    "--kills",
                    "21",
                    "--kill-every",
                    "1",
                    "--port",
                    &port,
                ],
            )
        });
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_every_kill_survived(&plant_rig, 40);
    assert_every_kill_survived(&bridge_rig, 21);
    let roles = &plant_rig["roles"];
    assert_eq!(roles["controller"]["killed"], 20);
    assert_eq!(roles["plant"]["killed"], 20);
    for role in ["bridge", "vehicle", "controller"] {
        let r = &bridge_rig["roles"][role];
        assert_eq!(r["killed"], 7, "{role}: {r}");
        // Every process's steps count, the killed ones' from their last status.
        assert!(r["steps"].as_u64().unwrap() > 10_000, "{role}: {r}");
    }
    assert_eq!(bridge_rig["rig_restarts"], 0, "{bridge_rig}");
    assert_eq!(plant_rig["rig_restarts"], 0, "{plant_rig}");
    // The plant's watchdog fired at least once per dead controller.
    assert!(roles["plant"]["failsafe_entries"].as_u64().unwrap() >= 20);
    // Every plant log says how its run ended: 20 killed, the last one by SIGINT with nothing
    // missing; a killed one holds whole rows up to its last flush.
    let mut killed = 0;
    for e in std::fs::read_dir(plant_dir.path()).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_some_and(|x| x == "csv") {
            let r = end_record(&path);
            if r.ended.starts_with("killed") {
                killed += 1;
            } else {
                assert_eq!(r.ended, "signal", "{}", path.display());
            }
        }
    }
    assert_eq!(killed, 20);
    assert_eq!(roles["plant"]["log_rows_missing_after_sigint"], 0);
}

fn flight_with_logs(
    d: &Domain,
    dir: &Path,
) -> (std::process::Child, std::process::Child, PathBuf, Events) {
    let log = dir.join("plant.csv");
    let flight = [
        "--law",
        "lqr",
        "--sync",
        "free",
        "--duration",
        "6",
        "--json",
    ];
    let mut p = flight.to_vec();
    p.extend(["--out", log.to_str().unwrap()]);
    let (plant, events) = d.spawn_with_events("plant", &p);
    let ctl = d.spawn("controller", &flight);
    (plant, ctl, log, events)
}

fn signal(pid: u32, sig: i32) {
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

#[test]
fn sigint_leaves_a_complete_log_and_an_end_record_saying_so() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let (plant, ctl, log, events) = flight_with_logs(&d, dir.path());
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(2));
    signal(plant.id(), libc::SIGINT);
    let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant");
    json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    let steps = pv["steps"].as_u64().unwrap();
    assert!(steps < 6000, "the flight should have been cut short");
    let rows = read_file(&log).unwrap();
    let r = end_record(&log);
    assert_eq!(r.ended, "signal");
    // Every step the plant took is in the log: states 0..=steps.
    assert_eq!(rows.len() as u64, steps + 1);
    assert_eq!(r.rows, rows.len() as u64);
    assert_eq!(r.last_t, Some(rows.last().unwrap().t));
    assert_eq!(pv["processes"]["plant"]["dropped_log_rows"], 0);
}

#[test]
fn a_killed_controller_leaves_the_plant_log_complete_to_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let (plant, mut ctl, log, events) = flight_with_logs(&d, dir.path());
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_millis(1500));
    kill9(&mut ctl);
    let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant");
    assert_eq!(pv["processes"]["plant"]["ended"], "completed");
    assert!(
        pv["processes"]["plant"]["failsafe_entries"]
            .as_u64()
            .unwrap()
            >= 1
    );
    let rows = read_file(&log).unwrap();
    assert_eq!(rows.len(), 6001);
    let r = end_record(&log);
    assert_eq!((r.ended.as_str(), r.rows), ("completed", 6001));
}

#[test]
fn a_killed_plant_leaves_a_whole_log_without_a_gap_up_to_its_death() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let log = dir.path().join("plant.csv");
    let seen = dir.path().join("ctl.csv");
    let flight = [
        "--law",
        "lqr",
        "--sync",
        "free",
        "--duration",
        "20",
        "--json",
    ];
    let mut p = flight.to_vec();
    p.extend(["--out", log.to_str().unwrap()]);
    let (mut plant, events) = d.spawn_with_events("plant", &p);
    let mut c = flight.to_vec();
    c.extend(["--out", seen.to_str().unwrap()]);
    let (ctl, ctl_events) = d.spawn_with_events("controller", &c);
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_millis(2500));
    // Killed once some rows are in the file (the writer, at nice 19, may not have run yet on a
    // loaded machine), so that there is a log to check.
    let rows_on_disk = || {
        let text = std::fs::read(&log).unwrap_or_default();
        text.iter()
            .filter(|b| **b == b'\n')
            .count()
            .saturating_sub(1)
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while rows_on_disk() < 100 && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let before = rows_on_disk();
    assert!(before >= 100, "the plant wrote {before} rows in a minute");
    kill9(&mut plant);
    assert!(
        ctl_events.wait_for("peer_lost", Duration::from_secs(10)),
        "the controller did not lose its plant: {}",
        ctl_events.dump()
    );
    signal(ctl.id(), libc::SIGINT);
    json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    // The plant could not say how it ended: no end record; a supervisor writes one for it.
    assert!(!end_record_path(&log).exists());
    let r = EndRecord::of_killed(&log, plant.id(), libc::SIGKILL).unwrap();
    assert!(
        r.rows >= before as u64,
        "{r:?}: fewer rows than were on disk before the kill"
    );
    // What reached the file is whole: every row up to the last newline parses (a row cut by
    // the kill is not counted), and the rows are the plant's steps from the first, one after
    // the other, none missing or twice.
    let bytes = std::fs::read(&log).unwrap();
    let whole = bytes.iter().rposition(|b| *b == b'\n').unwrap() + 1;
    let rows = hil_record::runlog::read(&bytes[..whole], &log).unwrap();
    assert_eq!(rows.len() as u64, r.rows);
    for (k, row) in rows.iter().enumerate() {
        assert!(
            (row.t - k as f64 / 1000.0).abs() < 1e-9,
            "row {k} is at t = {} s: a gap or a repeat in the log",
            row.t
        );
    }
    // How far short of the plant's death it ends depends on when the writer (at nice 19) last
    // ran: within one flush period (50 ms) on a quiet machine, seen 0.3 s behind with four busy
    // loops on two cores. That is a figure of the machine, printed here and not asserted.
    let last_answered = read_file(&seen).unwrap().last().unwrap().t;
    eprintln!(
        "the killed plant's log ends {:.3} s before the last State its controller answered",
        last_answered - r.last_t.unwrap()
    );
}

/// The children of `pid` (from /proc), with their command lines.
fn children(pid: u32) -> Vec<(u32, String)> {
    let text =
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap_or_default();
    text.split_whitespace()
        .filter_map(|c| c.parse().ok())
        .map(|c: u32| {
            let cmd = std::fs::read(format!("/proc/{c}/cmdline")).unwrap_or_default();
            (c, String::from_utf8_lossy(&cmd).replace('\0', " "))
        })
        .collect()
}

#[test]
fn hil_run_writes_the_end_record_of_a_plant_killed_under_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let log = dir.path().join("run.csv");
    let mut run = d.spawn(
        "run",
        &[
            "--sync",
            "free",
            "--duration",
            "20",
            "--out",
            log.to_str().unwrap(),
            "--json",
        ],
    );
    let _err = watch(&mut run);
    let plant = (0..200)
        .find_map(|_| {
            std::thread::sleep(Duration::from_millis(50));
            children(run.id())
                .into_iter()
                .find(|(_, cmd)| cmd.contains(" plant "))
        })
        .expect("hil run started no plant")
        .0;
    std::thread::sleep(Duration::from_secs(2));
    signal(plant, libc::SIGKILL);
    let o = run.wait_with_output().unwrap();
    assert!(
        !o.status.success(),
        "hil run must fail when its plant is killed"
    );
    let r = end_record(&log);
    assert_eq!(r.ended, "killed (signal 9)");
    assert_eq!(r.pid, plant);
    assert!(r.rows > 500, "{r:?}");
}

#[test]
fn the_shared_memory_and_the_iceoryx2_folder_are_the_owners_only() {
    use std::os::unix::fs::PermissionsExt;
    let d = Domain::new();
    // A folder that does not exist yet: the first process creates it, owner-only.
    let root = d.root_path().join("fresh");
    let root_arg = format!("{}/", root.display());
    let flight = [
        "--sync",
        "free",
        "--duration",
        "3",
        "--json",
        "--iox2-root",
        &root_arg,
        "--iox2-prefix",
        d.prefix(),
    ];
    let events = Events::new();
    let spawn = |sub: &str, extra: &[String]| {
        std::process::Command::new(HIL)
            .arg(sub)
            .args(flight)
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let plant = spawn("plant", &events.args());
    let ctl = spawn("controller", &[]);
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    let shm: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(d.prefix()))
        .map(|e| e.path())
        .collect();
    assert!(shm.len() > 5, "the rig's segments: {shm:?}");
    for p in &shm {
        assert_eq!(mode(p) & 0o077, 0, "{} is {:o}", p.display(), mode(p));
    }
    assert_eq!(mode(&root), 0o700, "{}", root.display());
    json_of(&plant.wait_with_output().unwrap(), "hil plant");
    json_of(&ctl.wait_with_output().unwrap(), "hil controller");
}
