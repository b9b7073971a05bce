//! `--mcap`: a flight recorded as MCAP opens in an independent reader (the Python `mcap`
//! package) with the expected channels and schemas, one message per step, log time = simulated
//! time, and values equal to the CSV log of the same run; a killed process leaves a file a
//! streaming reader reads up to its last chunk; `hil plot` draws a recording as it draws the
//! CSV; a path that cannot be written is refused up front.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{Domain, HIL, json_of, kill9, mcap_check};
use serde_json::Value;

const PER_STEP: [&str; 6] = [
    "/state",
    "/reference",
    "/command",
    "/loop",
    "/tf",
    "/reference/pose",
];

fn check(mcap: &Path, csv: Option<&Path>, stream: bool) -> Value {
    mcap_check(mcap, csv, stream)
}

fn assert_channels(v: &Value) {
    let ch = &v["channels"];
    for (topic, schema) in [
        ("/state", "hil.State"),
        ("/reference", "hil.Reference"),
        ("/command", "hil.Command"),
        ("/loop", "hil.LoopFigures"),
        ("/tf", "foxglove.FrameTransform"),
        ("/reference/pose", "foxglove.PoseInFrame"),
        ("/events", "hil.Event"),
        ("/status", "hil.Status"),
    ] {
        assert_eq!(ch[topic]["schema"], schema, "{topic}: {ch}");
        assert_eq!(ch[topic]["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(ch[topic]["message_encoding"], "json", "{topic}");
    }
}

fn assert_same_as_csv(v: &Value, steps: u64) {
    for t in PER_STEP {
        assert_eq!(v["counts"][t], steps, "{t}: {}", v["counts"]);
    }
    assert_eq!(v["one_message_per_step"], true);
    assert_eq!(v["state_steps_distinct"], true);
    assert_eq!(v["log_time_is_sim_time"], true);
    assert_eq!(v["publish_times_increase"], true);
    assert_eq!(v["csv_rows"], steps);
    assert_eq!(v["compared"], steps);
    assert_eq!(v["mismatches"], serde_json::json!([]), "{v}");
    assert_eq!(v["tf_frames"], serde_json::json!([["world", "quadrotor"]]));
    let norm = v["last_tf_quaternion_norm"].as_f64().unwrap();
    assert!((norm - 1.0).abs() < 1e-12, "{norm}");
}

#[test]
fn a_flight_recorded_by_hil_sim_opens_in_the_python_mcap_reader_with_every_channel_and_the_values_of_its_csv_log()
 {
    let dir = tempfile::tempdir().unwrap();
    let (csv, mcap) = (dir.path().join("a.csv"), dir.path().join("a.mcap"));
    let o = Command::new(HIL)
        .args(["sim", "--law", "fl", "--duration", "3", "--json", "--out"])
        .arg(&csv)
        .arg("--mcap")
        .arg(&mcap)
        .output()
        .unwrap();
    json_of(&o, "hil sim");
    let v = check(&mcap, Some(&csv), false);
    assert_channels(&v);
    assert_same_as_csv(&v, 3001);
    assert_eq!(v["cut"], Value::Null);
    assert_eq!(v["metadata"]["hil"]["law"], "fl");
    assert_eq!(v["metadata"]["hil"]["role"], "sim");
    assert_eq!(v["metadata"]["hil.end"]["ended"], "completed");
}

#[test]
fn lockstep_hil_run_records_the_plant_s_view_with_its_loop_figures_and_events_and_its_csv_stays_that_of_hil_sim()
 {
    let d = Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (csv, mcap) = (p("run.csv"), p("run.mcap"));
    let (csv_s, mcap_s) = (csv.display().to_string(), mcap.display().to_string());
    let o = d
        .hil(
            "run",
            &[
                "--sync",
                "lockstep",
                "--duration",
                "2",
                "--json",
                "--out",
                &csv_s,
                "--mcap",
                &mcap_s,
            ],
        )
        .output()
        .unwrap();
    let report = json_of(&o, "hil run --mcap");
    let o = Command::new(HIL)
        .args(["sim", "--duration", "2", "--json", "--out"])
        .arg(p("sim.csv"))
        .output()
        .unwrap();
    json_of(&o, "hil sim");
    assert_eq!(
        std::fs::read(p("run.csv")).unwrap(),
        std::fs::read(p("sim.csv")).unwrap(),
        "lockstep with --mcap is still byte for byte hil sim"
    );
    let plant = &report["processes"]["plant"];
    assert_eq!(plant["loop_allocations"], 0);
    let messages = plant["recording"]["mcap"]["messages"].as_u64().unwrap();
    assert!(messages > 12_000, "{messages} messages for 2001 steps");
    let v = check(&p("run.mcap"), Some(&p("run.csv")), false);
    assert_channels(&v);
    assert_same_as_csv(&v, 2001);
    // Every step carries the latency and the controller's compute of the command it applied.
    assert_eq!(v["loop_fields_measured"]["latency_ns"], 2001);
    assert_eq!(v["loop_fields_measured"]["compute_ns"], 2001);
    let events: Vec<&str> = v["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap())
        .collect();
    assert_eq!(events.first(), Some(&"peer_found"), "{events:?}");
    assert_eq!(events.last(), Some(&"ended"), "{events:?}");
    assert_eq!(v["metadata"]["hil"]["role"], "plant");
    assert_eq!(v["metadata"]["hil"]["sync"], "lockstep");
    assert_eq!(v["metadata"]["hil.end"]["ended"], "completed");
}

#[test]
fn the_controller_records_what_it_saw_and_sent_with_its_compute_and_the_same_values_as_its_csv() {
    let d = Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let mut plant = d.spawn(
        "plant",
        &[
            "--sync",
            "lockstep",
            "--duration",
            "1",
            "--json",
            "--peer-timeout",
            "20",
        ],
    );
    let (csv, mcap) = (p("seen.csv"), p("seen.mcap"));
    let (csv_s, mcap_s) = (csv.display().to_string(), mcap.display().to_string());
    let o = d
        .hil(
            "controller",
            &[
                "--sync",
                "lockstep",
                "--duration",
                "1",
                "--json",
                "--out",
                &csv_s,
                "--mcap",
                &mcap_s,
            ],
        )
        .output()
        .unwrap();
    let report = json_of(&o, "hil controller --mcap");
    let _ = plant.wait();
    let steps = report["log_rows"].as_u64().unwrap();
    assert!(steps > 900, "{report}");
    let v = check(&p("seen.mcap"), Some(&p("seen.csv")), false);
    assert_channels(&v);
    assert_same_as_csv(&v, steps);
    assert_eq!(v["loop_fields_measured"]["compute_ns"], steps);
    assert_eq!(v["metadata"]["hil"]["role"], "controller");
}

#[test]
fn a_plant_killed_in_flight_leaves_an_mcap_that_a_streaming_reader_and_hil_plot_read_up_to_its_last_chunk()
 {
    let d = Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("killed.mcap");
    let mcap_s = mcap.display().to_string();
    let (mut plant, events) = d.spawn_with_events(
        "plant",
        &["--sync", "free", "--duration", "20", "--mcap", &mcap_s],
    );
    let mut ctl = d.spawn("controller", &["--sync", "free", "--duration", "20"]);
    // A thousand steps in closed chunks at least, as a reader sees the file while it is
    // written (the writer thread may lag its loop on a loaded machine: waited for, not timed).
    let states = |v: &Value| v["counts"]["/state"].as_u64().unwrap_or(0);
    let mut before = 0;
    for _ in 0..300 {
        std::thread::sleep(Duration::from_millis(100));
        if !mcap.exists() {
            continue;
        }
        before = states(&check(&mcap, None, true));
        if before >= 1000 {
            break;
        }
    }
    assert!(
        before >= 1000,
        "only {before} states readable in flight: {}",
        events.dump()
    );
    kill9(&mut plant);
    kill9(&mut ctl);
    let v = check(&mcap, None, true);
    assert_ne!(v["cut"], Value::Null, "a killed file has no footer: {v}");
    // Nothing a reader had is lost by the kill, and what is read is every step from the first.
    let after = states(&v);
    assert!(
        after >= before,
        "{after} states after the kill, {before} before: {v}"
    );
    assert_eq!(
        v["state_steps_first_last"],
        serde_json::json!([0, after - 1])
    );
    assert_eq!(v["one_message_per_step"], true);
    assert_eq!(v["log_time_is_sim_time"], true);
    assert!(
        v["events"].as_array().unwrap().iter().any(|e| e == "armed"),
        "{v}"
    );
    let png = dir.path().join("killed.png");
    let o = Command::new(HIL)
        .arg("plot")
        .arg(&mcap)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
}

#[test]
fn hil_plot_draws_a_recording_exactly_as_it_draws_the_csv_log_of_the_same_flight() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let o = Command::new(HIL)
        .args([
            "sim",
            "--duration",
            "2",
            "--decimate",
            "5",
            "--json",
            "--out",
        ])
        .arg(p("a.csv"))
        .arg("--mcap")
        .arg(p("a.mcap"))
        .output()
        .unwrap();
    json_of(&o, "hil sim");
    for (log, png) in [("a.csv", "csv.png"), ("a.mcap", "mcap.png")] {
        let o = Command::new(HIL)
            .arg("plot")
            .arg(p(log))
            .args(["--title", "same", "--out"])
            .arg(p(png))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(
        std::fs::read(p("csv.png")).unwrap(),
        std::fs::read(p("mcap.png")).unwrap()
    );
}

#[test]
fn a_recording_that_cannot_be_written_or_served_is_refused_up_front_with_exit_2() {
    let d = Domain::new();
    // /proc exists and is a folder, so the path passes the option's check; no file can be made
    // there, not even by root.
    let unwritable = "/proc/hil-test-recording.mcap";
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let taken_addr = taken.local_addr().unwrap().to_string();
    let short = ["--duration", "0.2", "--peer-timeout", "20"];
    let mut cases: Vec<(&str, Vec<&str>, &str)> = Vec::new();
    for sub in ["sim", "run", "plant", "controller"] {
        let mut a: Vec<&str> = if sub == "sim" {
            vec!["--duration", "0.2"]
        } else {
            short.to_vec()
        };
        a.extend(["--mcap", unwritable]);
        cases.push((sub, a, "--mcap"));
    }
    cases.push((
        "vehicle",
        vec![
            "--link",
            "udp-listen://127.0.0.1:0",
            "--peer-timeout",
            "20",
            "--mcap",
            unwritable,
        ],
        "--mcap",
    ));
    for sub in ["run", "plant", "controller"] {
        let mut a = short.to_vec();
        a.extend(["--foxglove", &taken_addr]);
        cases.push((sub, a, "--foxglove"));
    }
    for (sub, args, option) in cases {
        let mut c = if sub == "sim" {
            let mut c = Command::new(HIL);
            c.arg(sub).args(&args);
            c
        } else {
            d.hil(sub, &args)
        };
        let o = c.stdin(Stdio::null()).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "hil {sub} {args:?}: {err}");
        assert!(err.contains(option), "hil {sub}: {err}");
        if option == "--mcap" {
            assert!(err.contains(unwritable), "hil {sub}: {err}");
        }
    }
    drop(taken);
    assert!(!Path::new(unwritable).exists());
}

#[test]
fn a_plant_stopped_by_sigint_in_flight_finishes_its_mcap_whole_with_every_step_of_its_csv_log() {
    let d = Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (csv_s, mcap_s) = (
        p("int.csv").display().to_string(),
        p("int.mcap").display().to_string(),
    );
    let (mut plant, events) = d.spawn_with_events(
        "plant",
        &[
            "--sync",
            "free",
            "--duration",
            "20",
            "--json",
            "--out",
            &csv_s,
            "--mcap",
            &mcap_s,
        ],
    );
    let mut ctl = d.spawn("controller", &["--sync", "free", "--duration", "20"]);
    let flown = (0..400).any(|_| {
        std::thread::sleep(Duration::from_millis(50));
        events
            .named("status")
            .iter()
            .any(|r| matches!(&r.kind, hil_record::events::EventKind::Status(s) if s.steps > 1000))
    });
    assert!(flown, "the plant did not fly: {}", events.dump());
    // SIGINT, as a user's Ctrl-C.
    unsafe {
        libc::kill(plant.id() as i32, libc::SIGINT);
    }
    let status = plant.wait().unwrap();
    assert!(
        status.code().is_some(),
        "the plant died of a signal: {status}"
    );
    kill9(&mut ctl);
    let v = check(&p("int.mcap"), Some(&p("int.csv")), false);
    assert_eq!(v["cut"], Value::Null, "{v}");
    assert_channels(&v);
    let rows = v["csv_rows"].as_u64().unwrap();
    assert!(rows > 1000, "{rows} rows");
    assert_same_as_csv(&v, rows);
    assert_eq!(v["metadata"]["hil.end"]["ended"], "signal");
    let events: Vec<&str> = v["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap())
        .collect();
    assert_eq!(events.last(), Some(&"ended"), "{events:?}");
}
