//! Bring your own controller: a Python LQR (hilrig + numpy), a C controller (libhil_ffi.so,
//! built here with the system `cc`) and a Rust one of the user's (examples/pid-controller, on
//! `hil::controller_main`) fly the paper's trajectory as the controller of `hil run`, lockstep
//! and free, with nothing of ours changed; a foreign controller's garbage is refused and counted
//! and its death is a lost controller, as with ours.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

mod common;
use common::*;
use serde_json::Value;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `PYTHON examples/python/lqr.py` as a `--controller-cmd`.
fn python_lqr() -> String {
    let py = python_program(&["hilrig", "numpy"]);
    format!("{py} {}", root().join("examples/python/lqr.py").display())
}

fn rows(path: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

/// `hil run` with `cmd` as the controller; its JSON report.
fn run_with(d: &Domain, cmd: &str, args: &[&str]) -> Value {
    let mut all = args.to_vec();
    all.extend(["--controller-cmd", cmd, "--json"]);
    let o = d.hil("run", &all).output().unwrap();
    json_of(&o, &format!("hil run --controller-cmd {cmd} {args:?}"))
}

/// The log of `hil sim --law lqr` over `seconds`.
fn sim_lqr(dir: &Path, seconds: &str) -> PathBuf {
    let out = dir.join("sim.csv");
    let o = Command::new(HIL)
        .args(["sim", "--law", "lqr", "--duration", seconds, "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// A free flight of the whole paper trajectory: tracked, stable, no command refused, no
/// failsafe; the figures the plant has of any controller are filled.
fn assert_flew_the_paper_free(v: &Value, who: &str) {
    assert_eq!(v["sync"], "free", "{who}");
    assert_eq!(v["steps"], 30_000, "{who}");
    assert_eq!(v["stable"], true, "{who}: {v}");
    assert!(
        v["rms_position_error_m"].as_f64().unwrap() < 0.05,
        "{who}: {}",
        v["rms_position_error_m"]
    );
    assert!(
        v["final_position_error_m"].as_f64().unwrap() < 0.02,
        "{who}"
    );
    let p = &v["processes"]["plant"];
    assert_eq!(p["rejected_samples"], 0, "{who}");
    assert_eq!(p["loop_allocations"], 0, "{who}");
    // It flew on the controller's commands (how many came in time depends on the machine: a
    // late one is held, and counted, not lost).
    let commands = p["controller_compute_ns"]["count"].as_u64().unwrap();
    assert!(commands > 1_000, "{who}: {commands} commands");
    assert_eq!(
        p["latency_ns"]["count"].as_u64().unwrap(),
        commands,
        "{who}"
    );
    assert!(
        v["processes"]["controller"]["controller_cmd"].is_string(),
        "{who}"
    );
}

#[test]
fn the_python_lqr_in_lockstep_flies_the_rust_lqr_s_trajectory_to_a_nanometre_at_every_step() {
    let dir = tempfile::tempdir().unwrap();
    let expect = rows(&sim_lqr(dir.path(), "30"));
    let got_path = dir.path().join("run.csv");
    let d = Domain::new();
    let v = run_with(
        &d,
        &python_lqr(),
        &[
            "--sync",
            "lockstep",
            "--wait",
            "sleep",
            "--out",
            got_path.to_str().unwrap(),
        ],
    );
    assert_eq!(v["law"], "python-lqr");
    assert_eq!(v["processes"]["controller"]["steps"], 30_001);
    assert_eq!(v["processes"]["controller"]["ended"], "end-of-run");
    assert_eq!(v["processes"]["plant"]["rejected_samples"], 0);
    let got = rows(&got_path);
    assert_eq!(got.len(), expect.len());
    let mut worst = 0.0f64;
    for (k, (a, b)) in got.iter().zip(&expect).enumerate() {
        assert_eq!(a[0], b[0], "row {k}: another time");
        for i in 1..=3 {
            let diff = (a[i] - b[i]).abs();
            worst = worst.max(diff);
            assert!(
                diff <= 1e-9,
                "row {k} (t = {}): position {i} off by {diff} m",
                a[0]
            );
        }
    }
    println!("python lqr vs rust lqr, lockstep, 30 s: largest position difference {worst:e} m");
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn the_python_lqr_flies_the_paper_trajectory_free_and_triggered_by_busy_poll_and_event() {
    let d = Domain::new();
    let v = run_with(&d, &python_lqr(), &["--sync", "free"]);
    assert_flew_the_paper_free(&v, "python free");
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    for wait in ["spin", "sleep"] {
        let d = Domain::new();
        let v = run_with(
            &d,
            &python_lqr(),
            &["--sync", "triggered", "--wait", wait, "--duration", "10"],
        );
        assert_eq!(v["steps"], 10_000, "{wait}");
        assert!(
            v["rms_position_error_m"].as_f64().unwrap() < 0.05,
            "{wait}: {v}"
        );
        let c = &v["processes"]["controller"];
        assert_eq!(c["wait"], wait);
        // Answered in time or late (held and counted): as many as the machine allows.
        let answered = c["steps"].as_u64().unwrap();
        assert!(answered > 500, "{wait}: {c}");
        assert_eq!(
            c["compute_ns"]["count"].as_u64().unwrap(),
            answered,
            "{wait}"
        );
        assert_eq!(v["processes"]["plant"]["rejected_samples"], 0, "{wait}");
    }
}

#[test]
fn the_c_controller_built_with_cc_flies_the_paper_trajectory_lockstep_and_free() {
    let dir = tempfile::tempdir().unwrap();
    let hover = cc_against_ffi(&root().join("examples/c/hover.c"), dir.path());
    let cmd = hover.display().to_string();
    let d = Domain::new();
    let v = run_with(&d, &cmd, &["--sync", "lockstep", "--wait", "sleep"]);
    assert_eq!(v["law"], "external");
    assert_eq!(v["stable"], true, "{v}");
    assert!(v["rms_position_error_m"].as_f64().unwrap() < 0.05, "{v}");
    assert_eq!(
        v["processes"]["plant"]["controller_compute_ns"]["count"],
        30_001
    );
    // No report of ours: the controller column comes from what the supervisor saw.
    assert_eq!(v["processes"]["controller"]["controller_cmd"], cmd.as_str());
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    let d = Domain::new();
    let v = run_with(&d, &cmd, &["--sync", "free"]);
    assert_flew_the_paper_free(&v, "c free");
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn a_rust_controller_of_the_user_s_flies_the_paper_trajectory_lockstep_and_free_allocating_nothing()
{
    let pid = built("hil-pid-controller", "pid-controller");
    let cmd = pid.display().to_string();
    let d = Domain::new();
    let v = run_with(&d, &cmd, &["--sync", "lockstep", "--wait", "sleep"]);
    assert_eq!(v["law"], "pid");
    assert_eq!(v["stable"], true, "{v}");
    assert!(v["rms_position_error_m"].as_f64().unwrap() < 0.01, "{v}");
    let c = &v["processes"]["controller"];
    assert_eq!(c["steps"], 30_001);
    assert_eq!(c["loop_allocations"], 0);
    assert_eq!(c["ended"], "end-of-run");
    let d = Domain::new();
    let v = run_with(&d, &cmd, &["--sync", "free"]);
    assert_flew_the_paper_free(&v, "pid free");
    assert_eq!(v["processes"]["controller"]["loop_allocations"], 0);
    // Started by hand it takes `hil controller`'s options (and refuses the law it has not).
    let o = Command::new(&pid).args(["--law", "lqr"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--law"));
    let o = Command::new(&pid).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    for option in [
        "--sync",
        "--run-id",
        "--iox2-prefix",
        "HIL_RUN_ID",
        "--events",
    ] {
        assert!(help.contains(option), "{option} not in:\n{help}");
    }
}

#[test]
fn a_foreign_controller_s_garbage_is_refused_and_counted_and_its_death_is_a_lost_controller() {
    let d = Domain::new();
    let (plant, ev) = d.spawn_with_events(
        "plant",
        &[
            "--run-id",
            "g",
            "--sync",
            "triggered",
            "--wait",
            "sleep",
            "--duration",
            "60",
            "--json",
        ],
    );
    let script = root().join("tests/peers/garbage_controller.py");
    let mut cmd = python_with(&["hilrig"]);
    cmd.arg(&script);
    for (k, v) in run_env(&d, "g", "triggered", "sleep", "60") {
        cmd.env(k, v);
    }
    let mut garbage = cmd.spawn().unwrap();
    assert!(
        ev.wait_for_n("rejected", 10, Duration::from_secs(30)),
        "no refusals: {}",
        ev.dump()
    );
    let why: Vec<String> = ev
        .named("rejected")
        .iter()
        .filter_map(|r| match &r.kind {
            hil_record::events::EventKind::Rejected { what, why, .. } => {
                Some(format!("{what}: {why}"))
            }
            _ => None,
        })
        .collect();
    assert!(
        why.iter()
            .any(|w| w.contains("RotorCommand") && w.contains("not finite")),
        "{why:?}"
    );
    assert!(why.iter().any(|w| w.contains("out of range")), "{why:?}");
    // The commands in between fly it: armed, and not in failsafe while it answers.
    assert_eq!(ev.count("failsafe_entered"), 0, "{}", ev.dump());
    kill9(&mut garbage);
    assert!(
        ev.wait_for("failsafe_entered", Duration::from_secs(10)),
        "a dead controller was not seen: {}",
        ev.dump()
    );
    signal_int(&plant);
    let o = plant.wait_with_output().unwrap();
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &v["processes"]["plant"];
    assert!(p["rejected_samples"].as_u64().unwrap() >= 10, "{p}");
    assert!(p["failsafe_entries"].as_u64().unwrap() >= 1, "{p}");
    assert_eq!(p["loop_allocations"], 0);
    // What the killed controller's node left, removed as a user would.
    let o = d.hil("clean", &["--json"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

fn signal_int(child: &std::process::Child) {
    // Safety: kill(2) of our own child, not yet reaped.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
}

/// The nudge (docs/contract.md): a side that spins does not wake its peer with each message,
/// so beside a peer that sleeps on the event it wakes it once its answer is late. Every pairing
/// of waits, the C and the Python controller against each plant wait, lockstep, 1 s of flight:
/// left to the sleeper's fallback wake-up (10 ms), each answer waits about 10 ms; woken, a
/// sleeper answers in tens of microseconds (a few milliseconds on a loaded machine). So the
/// median of the plant's State → command latency says which of the two happened.
#[test]
fn every_pairing_of_waits_is_woken_by_its_peer_not_left_to_the_fallback() {
    const FALLBACK_NS: u64 = 10_000_000;
    let dir = tempfile::tempdir().unwrap();
    let c = cc_against_ffi(&root().join("examples/c/hover.c"), dir.path());
    let c = c.display().to_string();
    let python = python_lqr();
    let mut left_to_the_fallback = Vec::new();
    for (who, cmd) in [("c", &c), ("python", &python)] {
        for ctl in ["sleep", "hybrid", "spin"] {
            for plant in ["sleep", "hybrid", "spin"] {
                let d = Domain::new();
                let line = format!("env HIL_WAIT={ctl} {cmd}");
                let args = ["--sync", "lockstep", "--wait", plant, "--duration", "1"];
                let v = run_with(&d, &line, &args);
                let p = &v["processes"]["plant"];
                let case = format!("{who} controller {ctl}, plant {plant}");
                assert_eq!(p["ended"], "completed", "{case}: {v}");
                assert_eq!(p["wait"], plant, "{case}");
                // Every control tick of 1 s at 1 kHz answered, the State at t = 0 too.
                assert_eq!(p["latency_ns"]["count"], 1001, "{case}: {p}");
                let p50 = p["latency_ns"]["p50"].as_u64().unwrap();
                eprintln!("{case}: latency p50 {:.1} µs", p50 as f64 / 1e3);
                if p50 >= FALLBACK_NS / 2 {
                    left_to_the_fallback.push(format!("{case}: p50 {p50} ns"));
                }
            }
        }
    }
    assert!(
        left_to_the_fallback.is_empty(),
        "answers waited for the fallback: {left_to_the_fallback:?}"
    );
}
