//! `--foxglove`: a Python client speaking the Foxglove WebSocket protocol (subprotocol
//! foxglove.websocket.v1, with the `websocket-client` package) subscribes during a `hil run`
//! and receives the State at the asked rate, the body's pose as a Foxglove FrameTransform and
//! the events; a client that never reads does not hold up the loop, and what it cannot take is
//! dropped and counted.

mod common;

use std::process::{Child, Command, Stdio};

use common::{Domain, json_of, python_with};
use serde_json::Value;

/// A free port on 127.0.0.1 for the live view.
fn free_addr() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().to_string()
}

fn client(addr: &str, topics: &str, seconds: f64, stuck: bool) -> Child {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/peers/foxglove_client.py"
    );
    let mut c: Command = python_with(&["websocket"]);
    c.arg(script).arg(format!("ws://{addr}")).args([
        "--topics",
        topics,
        "--seconds",
        &seconds.to_string(),
    ]);
    if stuck {
        c.arg("--stuck");
    }
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn run_with_live(d: &Domain, addr: &str, rate: &str, duration: &str) -> Child {
    d.hil(
        "run",
        &[
            "--duration",
            duration,
            "--json",
            "--foxglove",
            addr,
            "--foxglove-rate",
            rate,
        ],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn a_foxglove_protocol_client_subscribed_during_hil_run_receives_the_state_at_the_asked_rate() {
    let d = Domain::new();
    let addr = free_addr();
    let run = run_with_live(&d, &addr, "20", "8");
    let c = client(&addr, "/state,/tf,/events", 4.0, false);
    let co = c.wait_with_output().unwrap();
    let v = json_of(&co, "foxglove_client.py");
    let ro = run.wait_with_output().unwrap();
    let report = json_of(&ro, "hil run --foxglove");

    assert_eq!(v["subprotocol"], "foxglove.websocket.v1");
    assert_eq!(v["server_info"]["op"], "serverInfo");
    let chans = v["channels"].as_array().unwrap();
    let tf = chans
        .iter()
        .find(|c| c["topic"] == "/tf")
        .expect("/tf advertised");
    assert_eq!(tf["schemaName"], "foxglove.FrameTransform");
    assert_eq!(tf["encoding"], "json");
    assert_eq!(tf["schemaEncoding"], "jsonschema");
    let schema: Value = serde_json::from_str(tf["schema"].as_str().unwrap()).unwrap();
    assert_eq!(schema["title"], "foxglove.FrameTransform");
    assert!(v["statuses"].as_array().unwrap().is_empty(), "{v}");
    assert_eq!(v["state_log_time_matches_t"], true);
    assert!(v["time_frames"].as_u64().unwrap() > 0);

    // 20 messages a second: one State every 50 ms of the flight (free real time), counted in
    // simulated time so that the machine's load does not enter; the median over the messages.
    let t: Vec<f64> = v["state_t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(t.len() >= 30, "{} States in 4 s", t.len());
    assert!(t.windows(2).all(|w| w[1] > w[0]), "States out of order");
    let spacing = median(t.windows(2).map(|w| w[1] - w[0]).collect());
    assert!(
        (spacing - 0.05).abs() <= 0.0025,
        "median spacing {spacing} s, not 1/20 s"
    );
    // The pose of each State (the client may stop between the two).
    let (tf, state) = (
        v["received"]["/tf"].as_i64().unwrap(),
        v["received"]["/state"].as_i64().unwrap(),
    );
    assert!((tf - state).abs() <= 1, "{tf} poses, {state} States");

    let live = &report["processes"]["plant"]["recording"]["live"];
    assert_eq!(live["addr"], addr.as_str());
    assert!(live["clients"].as_u64().unwrap() >= 1, "{live}");
    assert!(
        live["sent"].as_u64().unwrap() >= 2 * t.len() as u64,
        "{live}"
    );
    assert_eq!(report["processes"]["plant"]["loop_allocations"], 0);
}

#[test]
fn a_client_that_never_reads_does_not_hold_up_the_loop_and_what_it_cannot_take_is_dropped_and_counted()
 {
    let d = Domain::new();
    // Without a client first, then with one that subscribes to everything at the loop's own
    // rate and never reads: the same flight, side by side in time.
    let addr = free_addr();
    let base = json_of(
        &run_with_live(&d, &addr, "1000", "8")
            .wait_with_output()
            .unwrap(),
        "hil run --foxglove (no client)",
    );
    let addr = free_addr();
    let run = run_with_live(&d, &addr, "1000", "8");
    let c = client(
        &addr,
        "/state,/reference,/command,/loop,/tf,/reference/pose,/events,/status",
        10.0,
        true,
    );
    let report = json_of(
        &run.wait_with_output().unwrap(),
        "hil run --foxglove (stuck client)",
    );
    let co = c.wait_with_output().unwrap();
    json_of(&co, "foxglove_client.py --stuck");

    let (p, b) = (&report["processes"]["plant"], &base["processes"]["plant"]);
    assert_eq!(p["ended"], "completed");
    assert_eq!(p["steps"], b["steps"]);
    let live = &p["recording"]["live"];
    assert_eq!(live["clients"], 1, "{live}");
    assert!(
        live["dropped"].as_u64().unwrap() > 0,
        "a client that never reads had nothing dropped: {live}"
    );
    // The loop never waited for it: no row lost by the loop, nothing allocated in it, and its
    // missed ticks those of the same flight without the client, but for the machine's noise (a
    // loop held by the socket would miss thousands).
    assert_eq!(p["dropped_log_rows"], 0);
    assert_eq!(p["loop_allocations"], 0);
    let (with, without) = (
        p["overruns"].as_u64().unwrap(),
        b["overruns"].as_u64().unwrap(),
    );
    assert!(
        with <= 2 * without + 100,
        "overruns {with} with a stuck client, {without} without"
    );
}
