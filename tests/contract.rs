//! The contract every controller signs: `hil contract --json` read off the Rust types, every
//! language's mirror held to it (Python's hilrig, C's hil.h), and a peer that breaks it refused
//! with a message that names the contract and the mismatch.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

mod common;
use common::*;
use serde_json::Value;

fn contract(d: &Domain, run_id: &str) -> Value {
    json_of(
        &d.hil("contract", &["--run-id", run_id, "--json"])
            .output()
            .unwrap(),
        "hil contract --json",
    )
}

/// The contract's messages without the units (a mirror has none to show).
fn without_units(messages: &Value) -> Value {
    let mut m = messages.clone();
    for msg in m.as_object_mut().unwrap().values_mut() {
        for f in msg["fields"].as_array_mut().unwrap() {
            f.as_object_mut().unwrap().remove("unit");
        }
    }
    m
}

#[test]
fn hil_contract_prints_both_messages_byte_by_byte_with_the_topics_settings_and_version() {
    let d = Domain::new();
    let c = contract(&d, "demo");
    assert_eq!(c["iceoryx2"], "0.10.0");
    assert_eq!(c["domain"]["run_id"], "demo");
    assert_eq!(c["domain"]["iox2_prefix"], d.prefix());
    let s = &c["messages"]["State"];
    assert_eq!(s["type_name"], "hil::State/v1");
    assert_eq!(
        (s["size"].as_u64(), s["align"].as_u64()),
        (Some(176), Some(8))
    );
    let x = s["fields"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["name"] == "x")
        .unwrap();
    assert_eq!(
        (x["offset"].as_u64(), x["count"].as_u64()),
        (Some(48), Some(12))
    );
    assert_eq!(x["type"], "f64");
    let r = &c["messages"]["RotorCommand"];
    assert_eq!(r["type_name"], "hil::RotorCommand/v1");
    assert_eq!(r["size"], 104);
    assert_eq!(c["flags"]["REQUEST"], 1);
    assert_eq!(c["flags"]["END_OF_RUN"], 2);
    assert_eq!(c["topics"]["state"], "hil/demo/state");
    assert_eq!(c["topics"]["rotor_cmd_event"], "hil/demo/rotor_cmd/event");
    assert_eq!(c["services"]["state"]["history_size"], 1);
    assert_eq!(c["services"]["rotor_cmd"]["history_size"], 0);
    assert!(c["services"]["state"]["max_subscribers"].as_u64().unwrap() >= 4);
    // The tables say the same.
    let o = d.hil("contract", &["--run-id", "demo"]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "hil::State/v1",
        "hil::RotorCommand/v1",
        "hil/demo/state",
        "iceoryx2 0.10.0",
    ] {
        assert!(text.contains(needle), "{needle} not in:\n{text}");
    }
}

#[test]
fn the_python_mirrors_of_hilrig_are_the_contract() {
    let d = Domain::new();
    let c = contract(&d, "py");
    let o = python_with(&["hilrig"])
        .args([
            "-c",
            "import hilrig, json; print(json.dumps(hilrig.describe('py')))",
        ])
        .output()
        .unwrap();
    let py = json_of(&o, "hilrig.describe()");
    assert_eq!(py["messages"], without_units(&c["messages"]));
    assert_eq!(py["flags"], c["flags"]);
    assert_eq!(py["topics"], c["topics"]);
    assert_eq!(py["services"], c["services"]);
    assert_eq!(py["iceoryx2"], c["iceoryx2"]);
}

#[test]
fn the_c_header_s_state_and_flags_are_the_contract() {
    let d = Domain::new();
    let c = contract(&d, "c");
    let dir = tempfile::tempdir().unwrap();
    let src =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/contract_mirror.c");
    let exe = cc_against_ffi(&src, dir.path());
    let o = Command::new(&exe).output().unwrap();
    let h = json_of(&o, "the C mirror");
    let want = without_units(&c["messages"]);
    assert_eq!(h["State"]["size"], want["State"]["size"]);
    assert_eq!(h["State"]["align"], want["State"]["align"]);
    assert_eq!(h["State"]["fields"], want["State"]["fields"]);
    assert_eq!(h["flags"], c["flags"]);
}

#[test]
fn a_python_mirror_of_another_layout_or_name_is_refused_naming_the_contract_and_the_difference() {
    // Each mirror differs from the contract in one way; hilrig refuses it before iceoryx2 is
    // asked, with exit code 2 (bad input) and the difference named.
    let cases = [
        (
            "class S(hilrig.State):\n    @staticmethod\n    def type_name(): return 'hil::State/v2'",
            "type_name",
            "hil::State/v2",
        ),
        (
            "class S(ctypes.Structure):\n    _fields_ = [(n, t) for n, t in hilrig.State._fields_ if n != 'step'] + [('step', ctypes.c_uint64)]\n    type_name = hilrig.State.type_name",
            "field",
            "'name': 'step'",
        ),
    ];
    for (mirror, what, named) in cases {
        let d = Domain::new();
        let script = format!(
            "import ctypes, sys, hilrig\n{mirror}\nsys.exit(hilrig.main(object(), state=S))\n"
        );
        let mut cmd = python_with(&["hilrig"]);
        cmd.args(["-c", &script]);
        for (k, v) in run_env(&d, "mm", "lockstep", "sleep", "1") {
            cmd.env(k, v);
        }
        let o = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        for needle in ["contract", "hil contract --json", what, named] {
            assert!(err.contains(needle), "{what}: `{needle}` not in: {err}");
        }
        assert!(!err.contains("Traceback"), "{err}");
        assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    }
}

#[test]
fn a_mirror_that_iceoryx2_refuses_is_explained_with_the_payload_types_of_both_sides() {
    let d = Domain::new();
    // The plant makes the services and waits for a controller.
    let mut plant = d.spawn(
        "plant",
        &[
            "--run-id",
            "ix",
            "--sync",
            "lockstep",
            "--peer-timeout",
            "20",
        ],
    );
    // Its four services (two messages, two events) are made before it waits.
    let start = std::time::Instant::now();
    while d
        .leftovers()
        .iter()
        .filter(|f| f.ends_with(".service"))
        .count()
        < 4
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the plant made no services"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let script = "import sys, hilrig\nclass S(hilrig.State):\n    @staticmethod\n    def type_name(): return 'hil::State/v2'\nsys.exit(hilrig.main(object(), state=S, check_mirrors=False))\n";
    let mut cmd = python_with(&["hilrig"]);
    cmd.args(["-c", script]);
    for (k, v) in run_env(&d, "ix", "lockstep", "sleep", "1") {
        cmd.env(k, v);
    }
    let o = cmd.output().unwrap();
    // Stopped as on a signal, so that it leaves its domain clean.
    // Safety: kill(2) of our own child, not yet reaped.
    unsafe {
        libc::kill(plant.id() as i32, libc::SIGTERM);
    }
    let _ = plant.wait();
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for needle in [
        "hil/ix/state",
        "does not match the contract",
        "`hil::State/v1`, 176 bytes, alignment 8",
        "`hil::State/v2`, 176 bytes, alignment 8",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
}

#[test]
fn a_plant_refuses_the_service_a_peer_with_another_mirror_made_naming_the_mismatch() {
    let d = Domain::new();
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/mismatched_peer.py");
    let mut cmd = python_with(&["iceoryx2"]);
    cmd.arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in run_env(&d, "old", "lockstep", "sleep", "1") {
        cmd.env(k, v);
    }
    let mut peer = cmd.spawn().unwrap();
    let mut line = String::new();
    BufReader::new(peer.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line.trim(), "ready", "the foreign peer did not start");
    let o = d
        .hil(
            "plant",
            &[
                "--run-id",
                "old",
                "--sync",
                "lockstep",
                "--peer-timeout",
                "2",
            ],
        )
        .output()
        .unwrap();
    drop(peer.stdin.take());
    let _ = peer.wait();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for needle in [
        "`hil/old/state` does not match the contract",
        "hil contract --json",
        "`hil::State/v0`, 168 bytes, alignment 8",
        "`hil::State/v1`, 176 bytes, alignment 8",
        "type name, size",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    assert!(
        !err.contains("IncompatibleTypes"),
        "a raw iceoryx2 name: {err}"
    );
}

#[test]
fn a_peer_of_another_iceoryx2_version_is_refused_on_both_sides_naming_the_versions() {
    // hilrig on iceoryx2 0.9.3 refuses to join, before iceoryx2 would.
    let d = Domain::new();
    let mut cmd = python_old_iceoryx2();
    cmd.args(["-c", "import sys, hilrig; sys.exit(hilrig.main(object()))"])
        .env(
            "PYTHONPATH",
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python"),
        );
    for (k, v) in run_env(&d, "v9", "lockstep", "sleep", "1") {
        cmd.env(k, v);
    }
    let o = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for needle in [
        "hil contract --json",
        "iceoryx2 0.10.0 exactly",
        "iceoryx2 0.9.3",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    // A raw iceoryx2 0.9.3 peer makes the State service first: the plant cannot read it, and
    // says why in the contract's terms.
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/mismatched_peer.py");
    let mut cmd = python_old_iceoryx2();
    cmd.arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in run_env(&d, "v9", "lockstep", "sleep", "1") {
        cmd.env(k, v);
    }
    let mut peer = cmd.spawn().unwrap();
    let mut line = String::new();
    BufReader::new(peer.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(
        line.trim(),
        "ready",
        "the iceoryx2 0.9.3 peer did not start"
    );
    let o = d
        .hil(
            "plant",
            &[
                "--run-id",
                "v9",
                "--sync",
                "lockstep",
                "--peer-timeout",
                "2",
            ],
        )
        .output()
        .unwrap();
    drop(peer.stdin.take());
    let _ = peer.wait();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for needle in [
        "`hil/v9/state` does not match the contract",
        "iceoryx2 0.10.0 (the contract's) cannot read it",
        "another iceoryx2 version",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    assert!(
        !err.contains("ServiceInCorruptedState"),
        "a raw iceoryx2 name: {err}"
    );
}
