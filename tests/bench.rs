//! `hil bench` end to end on a tiny matrix: the report has the documented shape, every
//! histogram has its .hgrm file, the plot is drawn. No figure is asserted (speed belongs in the
//! benchmark's output, not in tests).

use std::process::Command;

mod common;
use common::{Domain, HIL, in_default_folder, in_shm};

/// A folder of the test's own for the benchmark's iceoryx2 files, as `--iox2-root` takes it.
fn root_in(dir: &tempfile::TempDir) -> String {
    format!("{}/", dir.path().join("iox2").display())
}

#[test]
fn a_small_bench_writes_its_table_json_hgrm_files_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let (json, hgrm, png) = (
        dir.path().join("b.json"),
        dir.path().join("hgrm"),
        dir.path().join("b.png"),
    );
    let d = Domain::new();
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "bench",
            "--laws",
            "lqr",
            "--syncs",
            "triggered",
            "--waits",
            "hybrid",
            "--baselines",
            "udp,uds",
        ])
        .args(["--duration", "1", "--udp-port", "48600"])
        .args(d.args())
        .args([
            "--json",
            json.to_str().unwrap(),
            "--hgrm",
            hgrm.to_str().unwrap(),
            "--plot",
            png.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for needle in [
        "State → command latency",
        "lqr/triggered/hybrid/iceoryx2",
        "lqr/triggered/hybrid/udp",
        "floor: raw iceoryx2 round trip",
        "baseline / iceoryx2",
    ] {
        assert!(out.contains(needle), "the table lacks {needle}:\n{out}");
    }
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert!(v["machine"]["cpu_model"].is_string() && v["machine"]["cores"].as_u64().unwrap() >= 1);
    let cases = v["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 3);
    let transports: Vec<&str> = cases
        .iter()
        .map(|c| c["transport"].as_str().unwrap())
        .collect();
    assert_eq!(transports, ["iceoryx2", "udp", "uds"]);
    for c in cases {
        for key in [
            "name",
            "law",
            "sync",
            "wait",
            "transport",
            "steps",
            "overruns",
        ] {
            assert!(c.get(key).is_some(), "case lacks {key}");
        }
        for h in ["compute_ns", "latency_ns", "wake_late_ns", "period_ns"] {
            for k in ["count", "mean", "p50", "p90", "p99", "p999", "p9999", "max"] {
                assert!(c[h].get(k).is_some(), "{h} lacks {k}");
            }
            assert!(
                c[h]["count"].as_u64().unwrap() > 500,
                "{}: {h} {}",
                c["name"],
                c[h]
            );
        }
        assert_eq!(
            c["loop_allocations"],
            serde_json::json!([0, 0]),
            "{}",
            c["name"]
        );
    }
    assert!(v["floor"]["round_trip_ns"]["count"].as_u64().unwrap() > 1000);
    assert!(v["floor"]["round_trips_per_s"].as_f64().unwrap() > 0.0);
    // The floor paced as the cases are: 1 kHz, hybrid, about the case's second of round trips.
    let paced = &v["floor"]["paced_round_trip_ns"]["1000/hybrid"];
    assert!(paced["count"].as_u64().unwrap() > 500, "{}", v["floor"]);
    for c in cases {
        // What each process cost: its CPU time over the case, within the case's wall time.
        let wall = c["wall_ns"].as_u64().unwrap();
        assert!(wall > 1_000_000_000, "{}: wall {wall}", c["name"]);
        for role in ["plant", "controller"] {
            let cpu = c["cpu_ns"][role].as_u64().unwrap();
            assert!(
                cpu > 0 && cpu < 2 * wall,
                "{} {role}: {cpu} of {wall}",
                c["name"]
            );
        }
        let (p50, flat, paced_p50) = (
            c["latency_ns"]["p50"].as_f64().unwrap(),
            v["floor"]["round_trip_ns"]["p50"].as_f64().unwrap(),
            paced["p50"].as_f64().unwrap(),
        );
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9 * b.abs().max(1.0);
        assert!(close(c["vs_floor_p50"].as_f64().unwrap(), p50 / flat));
        assert!(close(
            c["vs_paced_floor_p50"].as_f64().unwrap(),
            p50 / paced_p50
        ));
        assert!(c["steps_per_s"].as_f64().unwrap() > 0.0);
    }
    assert!(
        v["floor"]["timer_loop_wake_late_ns"]["count"]
            .as_u64()
            .unwrap()
            > 500
    );
    assert_eq!(v["ratios"].as_array().unwrap().len(), 2);
    let files = std::fs::read_dir(&hgrm).unwrap().count();
    // Per case: the controller's compute, gap between States, wake-up lateness, period and step
    // time, and the plant's latency, the controller's compute as its commands say, gap between
    // commands, wake-up lateness, period and step time; then the three floors (flat out, paced,
    // the timer loop).
    assert_eq!(files, 3 * 11 + 3, "one .hgrm per histogram");
    assert!(
        hgrm.join("floor--paced_round_trip_ns--1000_hybrid.hgrm")
            .exists()
    );
    let text = std::fs::read_to_string(hgrm.join("floor--round_trip_ns.hgrm")).unwrap();
    assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)"));
    assert!(text.contains("Total count"));
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn the_bench_measures_lqi_like_every_other_law() {
    let d = Domain::new();
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["bench", "--laws", "lqi", "--syncs", "triggered,lockstep"])
        .args([
            "--waits",
            "hybrid",
            "--baselines",
            "none",
            "--duration",
            "1",
        ])
        .args(d.args())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for case in [
        "lqi/triggered/hybrid/iceoryx2",
        "lqi/lockstep/hybrid/iceoryx2",
    ] {
        assert!(out.contains(case), "the table lacks {case}:\n{out}");
    }
    assert!(!out.contains("FAILED"), "{out}");
}

#[test]
fn bench_bridge_adds_the_round_trip_through_the_bridge_next_to_its_iceoryx2_twin() {
    let dir = tempfile::tempdir().unwrap();
    let (json, hgrm) = (dir.path().join("b.json"), dir.path().join("hgrm"));
    let d = Domain::new();
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["bench", "--bridge", "--laws", "lqr", "--syncs", "lockstep"])
        .args(["--waits", "hybrid", "--baselines", "none", "--quick"])
        .args(["--udp-port", "48700"])
        .args(d.args())
        .args([
            "--json",
            json.to_str().unwrap(),
            "--hgrm",
            hgrm.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for needle in [
        "lqr/lockstep/hybrid/iceoryx2",
        "lqr/lockstep/hybrid/bridge",
        "bridge turnaround",
        "bridge on CPU 0, vehicle on CPU 0",
    ] {
        assert!(out.contains(needle), "the table lacks {needle}:\n{out}");
    }
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["settings"]["bridge_cpus"], serde_json::json!([0, 0]));
    let cases = v["cases"].as_array().unwrap();
    let names: Vec<&str> = cases.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["lqr/lockstep/hybrid/iceoryx2", "lqr/lockstep/hybrid/bridge"]
    );
    let bridge = &cases[1];
    assert_eq!(bridge["transport"], "bridge");
    // --quick: 2 s at 1 kHz in lockstep, one sample per step (state 0 is not a round trip).
    for h in [
        "latency_ns",
        "bridge_latency_ns",
        "compute_ns",
        "wake_late_ns",
    ] {
        assert!(
            bridge[h]["count"].as_u64().unwrap() >= 1999,
            "bridge row: {h} {}",
            bridge[h]
        );
    }
    assert!(bridge["loop_allocations"][0].is_u64() && bridge["loop_allocations"][1].is_u64());
    // Each of its three processes' CPU time; lockstep has no paced floor to be held against.
    for role in ["vehicle", "bridge", "controller"] {
        assert!(bridge["cpu_ns"][role].as_u64().unwrap() > 0, "{role}");
    }
    assert!(bridge["vs_paced_floor_p50"].is_null());
    assert!(
        v["floor"]["paced_round_trip_ns"]
            .as_object()
            .unwrap()
            .is_empty()
    );
    assert_eq!(cases[0]["bridge_latency_ns"]["count"], 0);
    let ratios = v["ratios"].as_array().unwrap();
    assert_eq!(ratios.len(), 1);
    assert_eq!(ratios[0]["baseline"], "lqr/lockstep/hybrid/bridge");
    assert_eq!(ratios[0]["iceoryx2"], "lqr/lockstep/hybrid/iceoryx2");
    for f in ["latency_ns", "bridge_latency_ns"] {
        let path = hgrm.join(format!("lqr_lockstep_hybrid_bridge--{f}.hgrm"));
        assert!(path.exists(), "no {}", path.display());
    }
}

#[test]
fn a_failed_case_is_reported_with_its_error_and_the_other_cases_are_still_measured() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("b.json");
    let d = Domain::new();
    // The udp case (the second, ports BASE + 2 and BASE + 3) finds its plant's port taken: a
    // real failure of that case alone (the iceoryx2 and uds cases use no UDP port).
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let base = taken.local_addr().unwrap().port() - 2;
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["bench", "--laws", "lqr", "--syncs", "lockstep"])
        .args(["--waits", "hybrid", "--baselines", "udp,uds", "--quick"])
        .args(["--udp-port", &base.to_string()])
        .args(d.args())
        .args(["--json", json.to_str().unwrap()])
        .output()
        .unwrap();
    drop(taken);
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    assert!(
        err.contains("1 of 3 cases failed") && err.contains("lqr/lockstep/hybrid/udp"),
        "{err}"
    );
    for needle in [
        "lqr/lockstep/hybrid/iceoryx2",
        "lqr/lockstep/hybrid/uds",
        "FAILED",
        "failed: 1 of 3 cases",
        "Address already in use",
    ] {
        assert!(out.contains(needle), "the table lacks {needle}:\n{out}");
    }
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let cases = v["cases"].as_array().unwrap();
    let names: Vec<&str> = cases.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "lqr/lockstep/hybrid/iceoryx2",
            "lqr/lockstep/hybrid/udp",
            "lqr/lockstep/hybrid/uds"
        ]
    );
    let failed = &cases[1];
    let why = failed["error"].as_str().unwrap();
    assert!(
        why.contains("the plant failed")
            && why.contains("bind")
            && why.contains(&format!("127.0.0.1:{}", base + 2)),
        "{why}"
    );
    for key in ["steps", "latency_ns", "loop_allocations"] {
        assert!(failed.get(key).is_none(), "the failed case has {key}");
    }
    for c in [&cases[0], &cases[2]] {
        assert!(c["error"].is_null(), "{}: {}", c["name"], c["error"]);
        // --quick: 2 s at 1 kHz in lockstep, one round trip per step but State 0's.
        assert!(
            c["latency_ns"]["count"].as_u64().unwrap() >= 1999,
            "{}: {}",
            c["name"],
            c["latency_ns"]
        );
    }
    let ratios = v["ratios"].as_array().unwrap();
    assert_eq!(ratios.len(), 1, "only the measured baseline: {ratios:?}");
    assert_eq!(ratios[0]["baseline"], "lqr/lockstep/hybrid/uds");
    // Every case, the failed one too, cleaned up after itself in the bench's domain.
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn a_bench_whose_case_fails_stops_the_others_cleanly_and_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = format!("hilbf{}_", std::process::id());
    let root = root_in(&dir);
    // The bridge case is the second (index 1): its vehicle listens on the base port + 2, taken
    // here, so it fails at once and the bench stops the bridge and the controller it started.
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let base = (taken.local_addr().unwrap().port() - 2).to_string();
    let o = Command::new(HIL)
        .args(["bench", "--bridge", "--laws", "lqr", "--syncs", "lockstep"])
        .args(["--waits", "hybrid", "--baselines", "none", "--quick"])
        .args(["--iox2-prefix", &prefix, "--iox2-root", &root])
        .args(["--udp-port", &base])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("the vehicle failed"), "{err}");
    let stray = in_default_folder(&prefix);
    assert!(stray.is_empty(), "left in the default folder: {stray:#?}");
    // Stopped with SIGTERM, not killed: they left their domain as on SIGINT, and `hil clean`
    // finds nothing to do.
    let o = Command::new(HIL)
        .args([
            "clean",
            "--json",
            "--iox2-prefix",
            &prefix,
            "--iox2-root",
            &root,
        ])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(o.status.success(), "{v}");
    assert_eq!(v["dead_nodes"], serde_json::json!([]), "{v}");
    assert_eq!(v["files_before"], 0, "{v}");
    let mut left: Vec<String> = Vec::new();
    let mut stack = vec![dir.path().join("iox2")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            } else {
                left.push(e.path().display().to_string());
            }
        }
    }
    left.extend(in_shm(&prefix));
    assert!(left.is_empty(), "left behind: {left:#?} ({v})");
}

#[test]
fn a_controller_program_of_the_user_s_is_measured_beside_ours_as_an_external_case() {
    let dir = tempfile::tempdir().unwrap();
    let hover = common::cc_against_ffi(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/c/hover.c"),
        dir.path(),
    );
    let json = dir.path().join("b.json");
    let d = Domain::new();
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "bench",
            "--laws",
            "lqr",
            "--syncs",
            "triggered",
            "--waits",
            "sleep",
        ])
        // --quick: the floor is not what this test is about, and a short one spins less beside
        // the other bench tests.
        .args(["--baselines", "none", "--quick"])
        .args(d.args())
        .arg("--controller-cmd")
        .arg(&hover)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains("external/triggered/sleep/iceoryx2"), "{out}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let cases = v["cases"].as_array().unwrap();
    let names: Vec<&str> = cases.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "lqr/triggered/sleep/iceoryx2",
            "external/triggered/sleep/iceoryx2"
        ]
    );
    let ext = &cases[1];
    assert_eq!(ext["law"], "external");
    assert_eq!(ext["controller_cmd"], hover.display().to_string().as_str());
    assert!(ext["error"].is_null(), "{ext}");
    for h in ["compute_ns", "latency_ns"] {
        assert!(ext[h]["count"].as_u64().unwrap() > 500, "{h}: {}", ext[h]);
    }
    assert!(cases[0].get("controller_cmd").is_none());
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}
