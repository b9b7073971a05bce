//! Late is not lost: a sample that misses its tick is held and counted; only a silence longer
//! than the watchdog's timeout is a lost peer (the plant's failsafe, the controller's "plant
//! lost"). Every stall here is much longer or much shorter than the timeout in force, so that a
//! loaded machine cannot turn one into the other.

use std::process::Child;
use std::time::Duration;

use serde_json::Value;

mod common;
use common::*;

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) of a child this test started and has not reaped.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

fn u(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("no count `{key}` in {v}"))
}

/// Stops `child` for `pause`, then lets it go on.
fn stall(child: &Child, pause: Duration) {
    signal(child, libc::SIGSTOP);
    std::thread::sleep(pause);
    signal(child, libc::SIGCONT);
}

#[test]
fn a_controller_stalled_shorter_than_the_timeout_leaves_late_commands_and_no_failsafe() {
    let d = Domain::new();
    let flight = ["--duration", "6", "--sync", "free", "--json"];
    let mut p = flight.to_vec();
    p.extend(["--cmd-timeout", "3"]);
    let (plant, events) = d.spawn_with_events("plant", &p);
    let mut c = flight.to_vec();
    c.extend(["--state-timeout", "3"]);
    let ctl = d.spawn("controller", &c);
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(1));
    stall(&ctl, Duration::from_millis(300));
    let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant");
    let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    let p = &pv["processes"]["plant"];
    // Held, counted tick by tick, not a lost controller.
    assert!(u(p, "late_commands") >= 250, "{p}");
    assert!(u(p, "longest_gap_ns") >= 250_000_000, "{p}");
    assert_eq!(u(p, "failsafe_entries"), 0, "{p}");
    assert_eq!(events.count("failsafe_entered"), 0, "{}", events.dump());
    assert_eq!(u(p, "lost_timeout_ns"), 3_000_000_000);
    assert_eq!(u(&cv["processes"]["controller"], "peer_lost"), 0, "{cv}");
    assert_eq!(pv["processes"]["plant"]["ended"], "completed");
}

#[test]
fn a_controller_stalled_longer_than_the_timeout_is_lost_once_and_found_again() {
    let d = Domain::new();
    let flight = ["--duration", "6", "--sync", "free", "--json"];
    let mut p = flight.to_vec();
    p.extend(["--cmd-timeout", "0.1"]);
    let (plant, events) = d.spawn_with_events("plant", &p);
    let ctl = d.spawn("controller", &flight);
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(1));
    stall(&ctl, Duration::from_secs(2));
    let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant");
    json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    let p = &pv["processes"]["plant"];
    assert!(u(p, "failsafe_entries") >= 1, "{p}");
    assert_eq!(u(p, "failsafe_entries"), u(p, "failsafe_exits"), "{p}");
    assert!(u(p, "longest_failsafe_ns") >= 1_500_000_000, "{p}");
    let entered = events.named("failsafe_entered");
    assert_eq!(
        entered.len() as u64,
        u(p, "failsafe_entries"),
        "{}",
        events.dump()
    );
    // The report counts what the events say.
    assert_eq!(
        p["events"]["failsafe_entered"].as_u64(),
        Some(entered.len() as u64),
        "{p}"
    );
}

#[test]
fn a_controller_started_long_before_its_plant_never_reports_the_plant_lost() {
    let d = Domain::new();
    let flight = ["--duration", "3", "--sync", "free", "--json"];
    let (ctl, ctl_events) = d.spawn_with_events("controller", &flight);
    std::thread::sleep(Duration::from_secs(1));
    let plant = d.spawn("plant", &flight);
    json_of(&plant.wait_with_output().unwrap(), "hil plant");
    let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    assert_eq!(ctl_events.count("peer_lost"), 0, "{}", ctl_events.dump());
    assert_eq!(u(&cv["processes"]["controller"], "peer_lost"), 0, "{cv}");
}

#[test]
fn a_triggered_controller_counts_the_states_it_skips_on_waking() {
    let d = Domain::new();
    // A short State timeout: most of what a stalled controller finds on waking is too old.
    let flight = ["--duration", "5", "--sync", "triggered", "--json"];
    let mut c = flight.to_vec();
    c.extend(["--state-timeout", "0.004"]);
    let mut p = flight.to_vec();
    p.extend(["--cmd-timeout", "5"]);
    let (plant, events) = d.spawn_with_events("plant", &p);
    let ctl = d.spawn("controller", &c);
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(1));
    stall(&ctl, Duration::from_millis(300));
    json_of(&plant.wait_with_output().unwrap(), "hil plant");
    let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    let c = &cv["processes"]["controller"];
    // On waking it held the newest 16 States its subscriber keeps (ipc.rs BUFFER), answered at
    // most the newest, and skipped the rest: each counted, stale if older than 4 ms, else late.
    assert!(u(c, "stale_states") >= 10, "{c}");
    assert!(u(c, "stale_states") + u(c, "late_states") >= 15, "{c}");
}

#[test]
fn a_controller_restarted_mid_flight_stops_at_the_end_of_the_run() {
    let d = Domain::new();
    // A peer timeout far longer than the wait below: stopping by it would fail the test.
    let flight = ["--duration", "6", "--sync", "free", "--peer-timeout", "120"];
    let (plant, events) = d.spawn_with_events("plant", &[&flight[..], &["--json"]].concat());
    let mut first = d.spawn("controller", &flight);
    assert!(events.wait_for("armed", Duration::from_secs(20)));
    std::thread::sleep(Duration::from_secs(1));
    kill9(&mut first);
    let (mut second, second_events) =
        d.spawn_with_events("controller", &[&flight[..], &["--json"]].concat());
    json_of(&plant.wait_with_output().unwrap(), "hil plant");
    // The plant has ended: the restarted controller sees the end of the run and stops.
    let ended = second_events.wait_for("ended", Duration::from_secs(30));
    if !ended {
        kill9(&mut second);
    }
    assert!(
        ended,
        "the restarted controller ran on: {}",
        second_events.dump()
    );
    let cv = json_of(
        &second.wait_with_output().unwrap(),
        "restarted hil controller",
    );
    assert_eq!(cv["processes"]["controller"]["ended"], "end-of-run", "{cv}");
}
