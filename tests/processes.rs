//! The plant and the controller as real processes over real iceoryx2 shared memory: lockstep
//! equals `hil sim`, a free real-time flight, watchdogs, isolation, cleanup, allocations.
//!
//! Every test has its own iceoryx2 domain (prefix and folder), so the tests run in parallel.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

mod common;
use common::*;

#[test]
fn lockstep_across_two_processes_equals_sim_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    for (law, control_rate) in [
        ("lqr", "1000"),
        ("fl", "1000"),
        ("lqr", "250"),
        ("fl", "250"),
    ] {
        let flight = [
            "--law",
            law,
            "--duration",
            "10",
            "--control-rate",
            control_rate,
        ];
        let expect = sim_log(
            dir.path(),
            &format!("sim-{law}-{control_rate}.csv"),
            &flight,
        );
        let got = dir.path().join(format!("run-{law}-{control_rate}.csv"));
        let d = Domain::new();
        let mut args = flight.to_vec();
        args.extend([
            "--sync",
            "lockstep",
            "--wait",
            "spin",
            "--out",
            got.to_str().unwrap(),
            "--json",
        ]);
        let v = json_of(
            &d.hil("run", &args).output().unwrap(),
            "hil run --sync lockstep",
        );
        assert_same_file(&got, &expect);
        assert_eq!(v["steps"], 10_000);
        assert_eq!(v["processes"]["plant"]["ended"], "completed");
        assert_eq!(v["processes"]["controller"]["ended"], "end-of-run");
        let expected_answers = if control_rate == "250" { 2501 } else { 10_001 };
        assert_eq!(v["processes"]["controller"]["steps"], expected_answers);
        assert!(v["steps_per_s"].as_f64().unwrap() > 0.0);
        assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    }
}

/// `P` such that UDP ports `P` and `P + 1` are free right now (the plant binds `P`, the
/// controller the next one, a moment later).
fn free_port_pair() -> u16 {
    loop {
        let a = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let p = a.local_addr().unwrap().port();
        if p < u16::MAX && std::net::UdpSocket::bind(("127.0.0.1", p + 1)).is_ok() {
            return p;
        }
    }
}

#[test]
fn lockstep_over_the_udp_and_uds_baselines_equals_sim_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    for transport in ["udp", "uds"] {
        for (law, control_rate) in [("lqr", "1000"), ("fl", "250")] {
            let flight = [
                "--law",
                law,
                "--duration",
                "5",
                "--control-rate",
                control_rate,
            ];
            let expect = sim_log(
                dir.path(),
                &format!("sim-{law}-{control_rate}.csv"),
                &flight,
            );
            let got = dir
                .path()
                .join(format!("run-{transport}-{law}-{control_rate}.csv"));
            let socks = tempfile::tempdir().unwrap();
            let port = free_port_pair().to_string();
            let d = Domain::new();
            let mut args = flight.to_vec();
            args.extend(["--sync", "lockstep", "--wait", "hybrid"]);
            args.extend(["--transport", transport, "--udp-port", &port]);
            args.extend(["--uds-dir", socks.path().to_str().unwrap()]);
            args.extend(["--out", got.to_str().unwrap(), "--json"]);
            let v = json_of(
                &d.hil("run", &args).output().unwrap(),
                &format!("hil run --sync lockstep --transport {transport}"),
            );
            assert_same_file(&got, &expect);
            assert_eq!(v["steps"], 5_000);
            for role in ["plant", "controller"] {
                assert_eq!(v["processes"][role]["transport"], transport, "{role}");
            }
            assert_eq!(v["processes"]["plant"]["ended"], "completed");
            assert_eq!(v["processes"]["controller"]["ended"], "end-of-run");
            let expected_answers = if control_rate == "250" { 1251 } else { 5001 };
            assert_eq!(v["processes"]["controller"]["steps"], expected_answers);
            let left: Vec<_> = std::fs::read_dir(socks.path()).unwrap().collect();
            assert!(left.is_empty(), "socket files left: {left:?}");
        }
    }
}

#[test]
fn lockstep_started_by_hand_in_two_shells_equals_sim() {
    let dir = tempfile::tempdir().unwrap();
    let flight = [
        "--law",
        "dlqr",
        "--duration",
        "5",
        "--reference",
        "paper-step",
    ];
    let expect = sim_log(dir.path(), "sim.csv", &flight);
    let got = dir.path().join("plant.csv");
    let d = Domain::new();
    // The controller first this time: either may start first and waits for its peer.
    let mut ctl_args = flight.to_vec();
    ctl_args.extend(["--sync", "lockstep", "--wait", "sleep", "--json"]);
    let ctl = d.spawn("controller", &ctl_args);
    std::thread::sleep(Duration::from_millis(300));
    let mut plant_args = flight.to_vec();
    plant_args.extend([
        "--sync",
        "lockstep",
        "--wait",
        "sleep",
        "--out",
        got.to_str().unwrap(),
        "--json",
    ]);
    let plant = d.spawn("plant", &plant_args);
    let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant");
    let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    assert_same_file(&got, &expect);
    assert_eq!(pv["log_rows"], 5001);
    assert_eq!(cv["processes"]["controller"]["steps"], 5001);
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn a_free_real_time_flight_follows_the_paper_and_fills_the_loop_figures() {
    let d = Domain::new();
    let v = json_of(&d.hil("run", &["--json"]).output().unwrap(), "hil run");
    assert_eq!(v["law"], "lqr");
    assert_eq!(v["sync"], "free");
    assert_eq!(v["stable"], true, "{v}");
    assert!(v["final_position_error_m"].as_f64().unwrap() < 0.02, "{v}");
    assert_eq!(v["steps"], 30_000);
    for role in ["plant", "controller"] {
        let p = &v["processes"][role];
        assert!(p["pid"].as_u64().unwrap() > 0);
        for h in ["wake_late_ns", "period_ns", "step_ns"] {
            assert!(
                p[h]["count"].as_u64().unwrap() > 25_000,
                "{role} {h}: {}",
                p[h]
            );
            for key in ["mean", "p50", "p90", "p99", "p999", "p9999", "max"] {
                assert!(p[h].get(key).is_some(), "{role} {h} lacks {key}");
            }
        }
        assert_eq!(p["rejected_samples"], 0, "{role}");
        assert_eq!(p["loop_allocations"], 0, "{role} allocated in its loop");
    }
    let plant = &v["processes"]["plant"];
    assert!(plant["latency_ns"]["count"].as_u64().unwrap() > 25_000);
    assert!(
        v["processes"]["controller"]["compute_ns"]["count"]
            .as_u64()
            .unwrap()
            > 25_000
    );
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn the_loops_allocate_nothing_after_start_up_in_every_sync_mode() {
    for sync in ["lockstep", "free", "triggered"] {
        let d = Domain::new();
        let v = json_of(
            &d.hil(
                "run",
                &["--sync", sync, "--duration", "3", "--law", "fl", "--json"],
            )
            .output()
            .unwrap(),
            sync,
        );
        for role in ["plant", "controller"] {
            let p = &v["processes"][role];
            assert_eq!(
                p["loop_allocations"], 0,
                "{sync}: the {role} loop allocated"
            );
            // iceoryx2 0.10's own per-loan reference count (upstream #101), counted apart: at
            // most one per message published, plus connection set-up.
            let published = p["steps"].as_u64().unwrap() + 10;
            let ipc = p["ipc_allocations"].as_u64().unwrap();
            assert!(
                ipc <= 2 * published + 200,
                "{sync} {role}: {ipc} iceoryx2 allocations"
            );
        }
    }
}

#[test]
fn a_killed_controller_puts_the_plant_in_failsafe_and_a_restarted_one_brings_it_out() {
    let d = Domain::new();
    let flight = ["--law", "fl", "--duration", "8", "--cmd-timeout", "0.02"];
    let (plant, events) = d.spawn_with_events("plant", &[&flight[..], &["--json"]].concat());
    let mut first = d.spawn("controller", &["--law", "fl", "--duration", "8"]);
    assert!(
        events.wait_for("armed", Duration::from_secs(20)),
        "the plant never took off: {}",
        events.dump()
    );
    std::thread::sleep(Duration::from_millis(1000));
    kill9(&mut first);
    assert!(
        events.wait_for("failsafe_entered", Duration::from_secs(3)),
        "no failsafe after the controller died: {}",
        events.dump()
    );
    // The new controller finds the dead one's resources and removes them at start.
    let second = d.spawn("controller", &["--law", "fl", "--duration", "8", "--json"]);
    let out = plant.wait_with_output().unwrap();
    let v = json_of(&out, "hil plant");
    let c2 = json_of(
        &second.wait_with_output().unwrap(),
        "restarted hil controller",
    );
    let p = &v["processes"]["plant"];
    assert!(p["failsafe_entries"].as_u64().unwrap() >= 1, "{p}");
    assert_eq!(
        p["failsafe_entries"], p["failsafe_exits"],
        "the plant must leave failsafe: {p}"
    );
    assert!(events.count("failsafe_left") >= 1, "{}", events.dump());
    let restarted = events.named("peer_restarted");
    assert_eq!(restarted.len(), 1, "{}", events.dump());
    assert_eq!(
        restarted[0].kind,
        hil_record::events::EventKind::PeerRestarted {
            peer: "controller".into()
        }
    );
    assert_eq!(v["processes"]["plant"]["ended"], "completed");
    assert!(c2["processes"]["controller"]["steps"].as_u64().unwrap() > 1000);
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn a_killed_plant_is_reported_by_the_controller() {
    let d = Domain::new();
    let (mut ctl, ctl_events) =
        d.spawn_with_events("controller", &["--duration", "20", "--peer-timeout", "2"]);
    let (mut plant, events) = d.spawn_with_events("plant", &["--duration", "20"]);
    assert!(
        events.wait_for("armed", Duration::from_secs(20)),
        "{}",
        events.dump()
    );
    std::thread::sleep(Duration::from_millis(500));
    kill9(&mut plant);
    let status = ctl.wait().unwrap();
    let lost = ctl_events.named("peer_lost");
    assert_eq!(lost.len(), 1, "{}", ctl_events.dump());
    let ended = ctl_events.named("ended");
    match &ended[..] {
        [e] => match &e.kind {
            hil_record::events::EventKind::Ended { how, error } => {
                assert_eq!(how, "error");
                let error = error.as_deref().unwrap_or("");
                assert!(error.contains("the plant has been silent"), "{error}");
            }
            other => panic!("{other:?}"),
        },
        other => panic!("not one ended record: {other:?}"),
    }
    assert_eq!(status.code(), Some(1), "{}", ctl_events.dump());
    // The controller's own exit removed the dead plant's resources (iceoryx2 cleans dead nodes
    // when a node of the domain goes).
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn the_resources_of_killed_processes_are_removed_at_the_next_start() {
    let d = Domain::new();
    let (mut plant, events) = d.spawn_with_events("plant", &["--duration", "20"]);
    let mut ctl = d.spawn("controller", &["--duration", "20"]);
    assert!(
        events.wait_for("armed", Duration::from_secs(20)),
        "{}",
        events.dump()
    );
    kill9(&mut plant);
    kill9(&mut ctl);
    // No survivor cleans up after them: their files stay until a process of the domain starts.
    assert!(!d.leftovers().is_empty());
    let o = d
        .hil("run", &["--sync", "lockstep", "--duration", "1", "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(err.contains("removed the stale resources"), "{err}");
    let v = json_of(&o, "the next run");
    assert_eq!(v["steps"], 1000);
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn two_runs_with_different_run_ids_at_once_do_not_interfere() {
    let dir = tempfile::tempdir().unwrap();
    let d = Domain::new();
    let runs: Vec<(String, PathBuf, Child)> = [("a", "lqr"), ("b", "fl")]
        .iter()
        .map(|(id, law)| {
            let out = dir.path().join(format!("{id}.csv"));
            let child = d
                .hil(
                    "run",
                    &[
                        "--run-id",
                        id,
                        "--law",
                        law,
                        "--duration",
                        "10",
                        "--sync",
                        "lockstep",
                        "--out",
                        out.to_str().unwrap(),
                        "--json",
                    ],
                )
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            (law.to_string(), out, child)
        })
        .collect();
    for (law, out, child) in runs {
        json_of(&child.wait_with_output().unwrap(), &law);
        let expect = sim_log(
            dir.path(),
            &format!("sim-{law}.csv"),
            &["--law", &law, "--duration", "10"],
        );
        assert_same_file(&out, &expect);
    }
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn sigint_stops_both_processes_cleanly_with_their_reports() {
    let d = Domain::new();
    let (plant, events) = d.spawn_with_events("plant", &["--duration", "30", "--json"]);
    let ctl = d.spawn("controller", &["--duration", "30", "--json"]);
    assert!(
        events.wait_for("armed", Duration::from_secs(20)),
        "{}",
        events.dump()
    );
    std::thread::sleep(Duration::from_millis(500));
    unsafe {
        libc::kill(plant.id() as i32, libc::SIGINT);
    }
    let pv = json_of(&plant.wait_with_output().unwrap(), "plant after SIGINT");
    let cv = json_of(
        &ctl.wait_with_output().unwrap(),
        "controller after the plant's end",
    );
    assert_eq!(pv["processes"]["plant"]["ended"], "signal");
    assert_eq!(cv["processes"]["controller"]["ended"], "end-of-run");
    assert!(pv["steps"].as_u64().unwrap() < 30_000);
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn a_process_waits_for_its_peer_and_says_what_it_waits_for() {
    let d = Domain::new();
    let o = d.hil("plant", &["--peer-timeout", "0.5"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("waiting for the controller") && err.contains("no controller after"),
        "{err}"
    );
    let o = d
        .hil("controller", &["--peer-timeout", "0.5"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("waiting for the plant") && err.contains("no plant after"),
        "{err}"
    );
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn bad_process_options_are_refused_with_exit_code_2() {
    for (sub, args, name) in [
        ("run", &["--sync", "sometimes"][..], "--sync"),
        ("run", &["--cpus", "0"][..], "--cpus"),
        ("plant", &["--run-id", "a/b"][..], "--run-id"),
        ("plant", &["--cmd-timeout", "-1"][..], "--cmd-timeout"),
        (
            "controller",
            &["--iox2-prefix", "no/slash"][..],
            "--iox2-prefix",
        ),
        ("controller", &["--rt-priority", "120"][..], "--rt-priority"),
        ("run", &["--control-rate", "300"][..], "--control-rate"),
    ] {
        let o = Command::new(HIL).arg(sub).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "hil {sub} {args:?}: {err}");
        assert!(
            err.contains(name),
            "hil {sub} {args:?}: `{err}` does not name {name}"
        );
    }
}

#[test]
fn the_controller_log_holds_exactly_the_states_the_plant_logged_and_the_commands_it_applied() {
    let dir = tempfile::tempdir().unwrap();
    let (plant_csv, ctl_csv) = (dir.path().join("plant.csv"), dir.path().join("ctl.csv"));
    let d = Domain::new();
    let flight = ["--law", "fl", "--duration", "3", "--sync", "lockstep"];
    let mut ctl_args = flight.to_vec();
    ctl_args.extend(["--out", ctl_csv.to_str().unwrap(), "--json"]);
    let ctl = d.spawn("controller", &ctl_args);
    let mut plant_args = flight.to_vec();
    plant_args.extend(["--out", plant_csv.to_str().unwrap(), "--json"]);
    let plant = d.spawn("plant", &plant_args);
    json_of(&plant.wait_with_output().unwrap(), "hil plant");
    let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    let p = hil_record::runlog::read_file(&plant_csv).unwrap();
    let c = hil_record::runlog::read_file(&ctl_csv).unwrap();
    assert_eq!(cv["log_rows"], c.len() as u64);
    assert_eq!(c.len(), 3001);
    assert_eq!(p.len(), c.len());
    for (k, (p, c)) in p.iter().zip(&c).enumerate() {
        // Lockstep: the controller saw each plant state bit for bit, and the plant applied
        // exactly the rotor speeds it commanded (no rotor saturates on this flight).
        assert_eq!(
            (p.t, p.state, p.reference),
            (c.t, c.state, c.reference),
            "row {k}"
        );
        assert_eq!(p.w, c.w, "row {k}");
        // The plant logs the thrust and moments of the applied speeds, the controller those
        // it asked for: the same up to the mixer's round trip.
        for i in 0..4 {
            assert!(
                (p.u[i] - c.u[i]).abs() <= 1e-9 * (1.0 + c.u[i].abs()),
                "row {k} u{i}"
            );
        }
    }
}

/// Each model error the plant can have beyond the paper, alone and all together: `(name,
/// config)`.
const MODEL_ERRORS: [(&str, &str); 5] = [
    ("motor-lag", "[plant]\nmotor_tau = 0.02\n"),
    (
        "gusts",
        "[disturbance]\ngust = [0.3, 0.2, 0.1]\ngust_tau = 0.5\nseed = 3\n",
    ),
    (
        "noise",
        "[disturbance]\nnoise = [0.005, 0.005, 0.005, 0.01, 0.01, 0.01, 0.002, 0.002, 0.002, \
         0.005, 0.005, 0.005]\nseed = 5\n",
    ),
    ("delay", "[disturbance]\ndelay_steps = 5\n"),
    (
        "all",
        "[plant]\nmotor_tau = 0.01\n[disturbance]\nforce = [0.2, 0.0, 0.0]\ngust = [0.2, 0.2, \
         0.2]\nnoise = [0.002, 0.002, 0.002, 0.005, 0.005, 0.005, 0.001, 0.001, 0.001, 0.002, \
         0.002, 0.002]\ndelay_steps = 3\nseed = 8\nmass_scale = 1.1\n",
    ),
];

#[test]
fn lockstep_equals_sim_bit_for_bit_with_each_model_error_on() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in MODEL_ERRORS {
        let config = dir.path().join(format!("{name}.toml"));
        std::fs::write(&config, text).unwrap();
        let config = config.to_str().unwrap();
        for (law, control_rate) in [("lqr", "1000"), ("fl", "250")] {
            let flight = [
                "--law",
                law,
                "--duration",
                "4",
                "--control-rate",
                control_rate,
                "--config",
                config,
            ];
            let tag = format!("{name}-{law}-{control_rate}");
            let expect = sim_log(dir.path(), &format!("sim-{tag}.csv"), &flight);
            let calm = sim_log(
                dir.path(),
                &format!("calm-{tag}.csv"),
                &flight[..flight.len() - 2],
            );
            // The error is on: the flight is not today's.
            assert_ne!(
                std::fs::read(&expect).unwrap(),
                std::fs::read(&calm).unwrap(),
                "{tag}"
            );
            let got = dir.path().join(format!("run-{tag}.csv"));
            let d = Domain::new();
            let mut args = flight.to_vec();
            args.extend(["--sync", "lockstep", "--wait", "hybrid"]);
            args.extend(["--out", got.to_str().unwrap(), "--json"]);
            let v = json_of(&d.hil("run", &args).output().unwrap(), &tag);
            assert_same_file(&got, &expect);
            assert_eq!(v["processes"]["plant"]["ended"], "completed", "{tag}");
            assert_eq!(v["processes"]["controller"]["rejected_samples"], 0, "{tag}");
        }
    }
}

#[test]
fn the_controller_process_sees_the_plants_state_of_delay_steps_ago_plus_noise() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in [
        ("delay", "[disturbance]\ndelay_steps = 7\n"),
        (
            "noise",
            "[disturbance]\nnoise = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
        ),
    ] {
        let config = dir.path().join(format!("{name}.toml"));
        std::fs::write(&config, text).unwrap();
        let flight = [
            "--law",
            "lqr",
            "--duration",
            "2",
            "--reference",
            "paper-step",
            "--config",
            config.to_str().unwrap(),
        ];
        let (truth, seen) = (dir.path().join("truth.csv"), dir.path().join("seen.csv"));
        let d = Domain::new();
        let mut ctl_args = flight.to_vec();
        ctl_args.extend([
            "--sync",
            "lockstep",
            "--out",
            seen.to_str().unwrap(),
            "--json",
        ]);
        let ctl = d.spawn("controller", &ctl_args);
        let mut plant_args = flight.to_vec();
        plant_args.extend([
            "--sync",
            "lockstep",
            "--out",
            truth.to_str().unwrap(),
            "--json",
        ]);
        let plant = d.spawn("plant", &plant_args);
        json_of(&plant.wait_with_output().unwrap(), "hil plant");
        json_of(&ctl.wait_with_output().unwrap(), "hil controller");
        let rows = |p: &Path| -> Vec<Vec<f64>> {
            std::fs::read_to_string(p)
                .unwrap()
                .lines()
                .skip(1)
                .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
                .collect()
        };
        let (truth, seen) = (rows(&truth), rows(&seen));
        assert_eq!(truth.len(), seen.len(), "{name}");
        // Columns 1..=12 are the state.
        for k in 0..truth.len() {
            assert_eq!(truth[k][0], seen[k][0], "{name}: time of row {k}");
            if name == "delay" {
                let then = &truth[k.saturating_sub(7)];
                assert_eq!(&seen[k][1..13], &then[1..13], "{name}: row {k}");
            } else {
                assert_eq!(&seen[k][2..13], &truth[k][2..13], "{name}: row {k}");
            }
        }
        if name == "noise" {
            let n = truth.len() as f64;
            let sd = (truth
                .iter()
                .zip(&seen)
                .map(|(t, s)| (s[1] - t[1]).powi(2))
                .sum::<f64>()
                / n)
                .sqrt();
            assert!((sd / 0.01 - 1.0).abs() < 0.1, "noise on x: σ {sd}");
        }
    }
}

#[test]
fn lqi_flies_in_every_sync_mode_and_lockstep_equals_sim_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    // A heavier plant than the controller believes: lqi integrates the sag away.
    let config = dir.path().join("heavy.toml");
    std::fs::write(&config, "[disturbance]\nmass_scale = 1.2\n").unwrap();
    let config = config.to_str().unwrap();
    for control_rate in ["1000", "250"] {
        let flight = [
            "--law",
            "lqi",
            "--duration",
            "10",
            "--control-rate",
            control_rate,
            "--config",
            config,
        ];
        let expect = sim_log(dir.path(), &format!("sim-lqi-{control_rate}.csv"), &flight);
        let got = dir.path().join(format!("run-lqi-{control_rate}.csv"));
        let d = Domain::new();
        let mut args = flight.to_vec();
        args.extend([
            "--sync",
            "lockstep",
            "--out",
            got.to_str().unwrap(),
            "--json",
        ]);
        let v = json_of(&d.hil("run", &args).output().unwrap(), "lockstep lqi");
        assert_same_file(&got, &expect);
        assert_eq!(v["law"], "lqi");
    }
    // Real time, free and triggered: 30 s, the integrator answering whatever States come.
    for sync in ["free", "triggered"] {
        let d = Domain::new();
        let args = ["--law", "lqi", "--sync", sync, "--config", config, "--json"];
        let v = json_of(&d.hil("run", &args).output().unwrap(), sync);
        let fin = v["final_position_error_m"].as_f64().unwrap();
        // lqr would sag 1.96 m here.
        assert!(fin < 0.02, "{sync}: final error {fin} m: {v}");
        assert_eq!(v["stable"], true, "{sync}: {v}");
        for role in ["plant", "controller"] {
            assert_eq!(v["processes"][role]["loop_allocations"], 0, "{sync} {role}");
        }
    }
}
