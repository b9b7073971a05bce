//! `hil sweep`: the analytic steady states of a model error reproduced by a sweep, lqi removing
//! them, the same JSON whatever the threads, a sweep's flight equal to `hil sim`'s, margins by
//! bisection, the heat map.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

mod common;
use common::{HIL, json_of};

/// `hil sweep ARGS --json FILE`: the JSON, after checking the command succeeded.
fn sweep(dir: &Path, name: &str, args: &[&str]) -> Value {
    let out = dir.join(name);
    let o = Command::new(HIL)
        .arg("sweep")
        .args(args)
        .args(["--json", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "hil sweep {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

fn run_of<'a>(v: &'a Value, law: &str) -> &'a Value {
    v["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["law"] == law)
        .unwrap_or_else(|| panic!("no {law} run in {v}"))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// K_z of the lqr design: the gain of u1 on z.
fn lqr_kz() -> f64 {
    let o = Command::new(HIL)
        .args(["gains", "--law", "lqr", "--json"])
        .output()
        .unwrap();
    f(&json_of(&o, "hil gains")["K"][0][2])
}

#[test]
fn a_sweep_reproduces_the_analytic_sag_of_a_mass_error_and_lqi_removes_it() {
    let dir = tempfile::tempdir().unwrap();
    let v = sweep(
        dir.path(),
        "mass.json",
        &[
            "--laws",
            "lqr,fl,lqi",
            "--vary",
            "disturbance.mass_scale=1.2",
            "--duration",
            "60",
        ],
    );
    // No integral action: U1 = m·g − K_z·e must carry 0.2·m·g more (lqr), ν_z = −k1·e must
    // make up 0.2·g (fl, Table II's k1 = 3.16).
    let (m, g) = (1.0, 9.81);
    for (law, predicted) in [("lqr", 0.2 * m * g / lqr_kz()), ("fl", 0.2 * g / 3.16)] {
        let r = run_of(&v, law);
        let sag = 1.0 - f(&r["final_position"][2]);
        assert!(
            (sag - predicted).abs() < 1e-3 * predicted,
            "{law}: sag {sag}, predicted {predicted}"
        );
        assert!(
            (f(&r["final_position_error_m"]) - predicted).abs() < 1e-3 * predicted,
            "{law}: {r}"
        );
        assert_eq!(r["stable"], true, "{law}");
        assert_eq!(r["values"]["disturbance.mass_scale"], 1.2);
    }
    assert!((0.2 * m * g / lqr_kz() - 1.962).abs() < 1e-3);
    let lqi = run_of(&v, "lqi");
    assert_eq!(lqi["stable"], true);
    assert!(f(&lqi["final_position_error_m"]) < 1e-6, "{lqi}");
}

#[test]
fn lqi_removes_the_offset_of_a_constant_wind_that_the_other_laws_keep() {
    let dir = tempfile::tempdir().unwrap();
    let v = sweep(
        dir.path(),
        "wind.json",
        &[
            "--laws",
            "lqr,dlqr,fl,lqi",
            "--vary",
            "disturbance.force[0]=0.5",
            "--duration",
            "60",
        ],
    );
    for law in ["lqr", "dlqr", "fl"] {
        let r = run_of(&v, law);
        // Pushed downwind (+x) and held there.
        assert!(f(&r["final_position"][0]) > 0.1, "{law}: {r}");
        assert!(f(&r["final_position_error_m"]) > 0.1, "{law}: {r}");
    }
    let lqi = run_of(&v, "lqi");
    assert!(f(&lqi["final_position_error_m"]) < 1e-6, "{lqi}");
    assert_eq!(lqi["stable"], true);
}

#[test]
fn the_same_sweep_gives_the_same_json_on_one_thread_and_on_every_core() {
    let dir = tempfile::tempdir().unwrap();
    let grid = [
        "--laws",
        "lqr,fl,lqi",
        "--vary",
        "disturbance.gust=0,0.3",
        "--vary",
        "disturbance.delay_steps=0,4",
        "--vary",
        "disturbance.noise[0]=0.01",
        "--duration",
        "6",
        "--seed",
        "5",
    ];
    let one = sweep(
        dir.path(),
        "one.json",
        &[&grid[..], &["--jobs", "1"]].concat(),
    );
    let every = sweep(dir.path(), "every.json", &grid);
    let three = sweep(
        dir.path(),
        "three.json",
        &[&grid[..], &["--jobs", "3"]].concat(),
    );
    let text = |n: &str| std::fs::read(dir.path().join(n)).unwrap();
    assert_eq!(text("one.json"), text("every.json"));
    assert_eq!(text("one.json"), text("three.json"));
    assert_eq!(one["runs"].as_array().unwrap().len(), 12);
    assert_eq!(one, every);
    assert_eq!(one, three);
    // The grid in order: the law, then the first key slowest.
    let r = &one["runs"][3];
    assert_eq!(r["law"], "lqr");
    assert_eq!(r["values"]["disturbance.gust"], 0.3);
    assert_eq!(r["values"]["disturbance.delay_steps"], 4);
    // The seed is the gusts' and the noise's: another seed, other flights.
    let other = [&grid[..grid.len() - 1], &["6"]].concat();
    let v = sweep(dir.path(), "other.json", &other);
    assert_ne!(v["runs"][3], one["runs"][3]);
    assert_ne!(v["runs"][0], one["runs"][0]);
}

#[test]
fn a_sweep_flight_is_the_flight_of_hil_sim_with_the_same_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let v = sweep(
        dir.path(),
        "s.json",
        &[
            "--laws",
            "fl,lqi",
            "--vary",
            "plant.motor_tau=0.02",
            "--vary",
            "disturbance.inertia_scale=1.2",
            "--duration",
            "8",
        ],
    );
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        "[plant]\nmotor_tau = 0.02\n[disturbance]\ninertia_scale = [1.2, 1.2, 1.2]\n",
    )
    .unwrap();
    for law in ["fl", "lqi"] {
        let o = Command::new(HIL)
            .args(["sim", "--law", law, "--duration", "8", "--json", "--config"])
            .arg(&config)
            .output()
            .unwrap();
        let s = json_of(&o, "hil sim");
        let r = run_of(&v, law);
        for key in [
            "rms_position_error_m",
            "max_position_error_m",
            "final_position_error_m",
            "stable",
        ] {
            assert_eq!(r[key], s[key], "{law} {key}");
        }
        assert_eq!(r["saturated_updates"], s["saturated_control_updates"]);
    }
}

#[test]
fn the_lqr_mass_margin_is_where_its_sag_reaches_the_tolerance_and_lqi_has_far_more() {
    let dir = tempfile::tempdir().unwrap();
    let tol = 0.1;
    let v = sweep(
        dir.path(),
        "margin.json",
        &[
            "--laws",
            "lqr,lqi",
            "--margin",
            "disturbance.mass_scale=0.5:1.5",
            "--tolerance",
            "0.1",
            "--duration",
            "40",
        ],
    );
    let margins = v["margins"].as_array().unwrap();
    let of = |law: &str| margins.iter().find(|m| m["law"] == law).unwrap();
    let lqr = of("lqr");
    // The sag (s − 1)·m·g / K_z reaches the tolerance at s = 1 ± tol·K_z / (m·g).
    let edge = tol * lqr_kz() / 9.81;
    for (side, expect) in [("highest", 1.0 + edge), ("lowest", 1.0 - edge)] {
        let e = &lqr[side];
        assert_eq!(e["limit"], "tolerance", "{lqr}");
        assert!(
            (f(&e["value"]) - expect).abs() < 2e-4,
            "{side}: {e}, expected {expect}"
        );
        // Bracketed: the next value tried beyond failed, within the bisection's width.
        assert!((f(&e["failed_at"]) - f(&e["value"])).abs() < 1e-4, "{e}");
    }
    let lqi = of("lqi");
    assert_eq!(lqi["nominal_passes"], true);
    assert!(f(&lqi["highest"]["value"]) > 1.4, "{lqi}");
    assert!(f(&lqi["lowest"]["value"]) < 0.6, "{lqi}");
}

#[test]
fn the_heat_map_is_a_png_with_one_panel_per_law() {
    let dir = tempfile::tempdir().unwrap();
    let png = |laws: &str| {
        let out = dir.path().join(format!("{}.png", laws.replace(',', "_")));
        let o = Command::new(HIL)
            .args(["sweep", "--laws", laws, "--duration", "1"])
            .args(["--vary", "disturbance.mass_scale=0.9,1.1"])
            .args(["--vary", "plant.motor_tau=0,0.05,0.2"])
            .arg("--plot")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height, big-endian.
        let dim = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
        (dim(16), dim(20))
    };
    let (w1, h1) = png("lqr");
    let (w3, h3) = png("lqr,fl,lqi");
    let (w4, h4) = png("lqr,dlqr,fl,lqi");
    assert!(w3 > 2 * w1 && h3 == h1, "{w1}x{h1} vs {w3}x{h3}");
    assert!(w4 == w3 && h4 > h3, "a second row: {w4}x{h4}");
}

#[test]
fn a_bad_value_is_refused_before_any_flight_with_its_key_named() {
    for (args, named) in [
        (
            vec!["--vary", "disturbance.mass_scale=1,-1"],
            "`disturbance.mass_scale` must be > 0",
        ),
        (
            vec!["--vary", "plant.motor_tau=-0.1"],
            "`plant.motor_tau` must be >= 0",
        ),
        (vec!["--vary", "plant.mas=1"], "`plant.mas`"),
        (
            vec!["--vary", "disturbance.delay_steps=2.5"],
            "`disturbance.delay_steps`",
        ),
        (
            vec!["--seed", "1", "--vary", "disturbance.seed=1,2"],
            "--seed and --vary disturbance.seed",
        ),
        (
            vec!["--vary", "plant.m=1", "--vary", "plant.m=2"],
            "varied twice",
        ),
    ] {
        let o = Command::new(HIL).arg("sweep").args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(named), "{args:?}: {err}");
        // Refused at once: no flight was made (no table on stdout).
        assert!(o.stdout.is_empty(), "{args:?}");
    }
}
