//! The `hil` binary as a user runs it: sim, gains, plot, and how bad input is refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;

fn hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .output()
        .expect("hil runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(args: &[&str]) -> serde_json::Value {
    let o = hil(args);
    assert!(o.status.success(), "hil {args:?}: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stdout(&o)))
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn two_sim_runs_write_byte_identical_logs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    for law in ["lqr", "fl"] {
        for out in [&a, &b] {
            let o = hil(&[
                "sim",
                "--law",
                law,
                "--duration",
                "5",
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{}", stderr(&o));
        }
        let (ta, tb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(ta, tb, "{law}: the two logs differ");
        let text = String::from_utf8(ta).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap(),
            "t,x,y,z,vx,vy,vz,phi,theta,psi,dphi,dtheta,dpsi,x_ref,y_ref,z_ref,psi_ref,u1,u2,u3,u4,w1,w2,w3,w4"
        );
        assert_eq!(lines.count(), 5001, "one row per plant step, t = 0 to 5 s");
    }
}

#[test]
fn decimate_keeps_every_nth_plant_step() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.csv");
    let o = hil(&[
        "sim",
        "--duration",
        "2",
        "--decimate",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    let times: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(times.len(), 201);
    assert_eq!(&times[..3], &["0.0", "0.01", "0.02"]);
}

#[test]
fn sim_json_has_every_documented_key_and_nothing_else_on_stdout() {
    let v = json(&["sim", "--law", "fl", "--duration", "30", "--json"]);
    for key in [
        "law",
        "reference",
        "duration_s",
        "plant_rate_hz",
        "control_rate_hz",
        "steps",
        "rms_position_error_m",
        "max_position_error_m",
        "final_position_error_m",
        "max_abs_phi_rad",
        "max_abs_theta_rad",
        "rotor_speed_min_rad_s",
        "rotor_speed_max_rad_s",
        "saturated_control_updates",
        "stable",
        "steps_per_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["law"], "fl");
    assert_eq!(v["reference"], "paper");
    assert_eq!(v["steps"], 30000);
    assert_eq!(v["stable"], true);
    assert!(v["final_position_error_m"].as_f64().unwrap() < 0.01);
}

#[test]
fn fl_paper_is_reported_not_stable() {
    let v = json(&["sim", "--law", "fl-paper", "--json"]);
    assert_eq!(v["stable"], false);
    let o = hil(&["sim", "--law", "fl-paper"]);
    assert!(o.status.success());
    assert!(
        stdout(&o).contains("stable                     NO"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn gains_json_has_the_documented_shape_for_every_law() {
    for law in ["lqr", "dlqr"] {
        let v = json(&["gains", "--law", law, "--json"]);
        assert_eq!(v["law"], law);
        let k = v["K"].as_array().unwrap();
        assert_eq!(k.len(), 4);
        assert!(k.iter().all(|row| row.as_array().unwrap().len() == 12));
        let eig = v["eigenvalues"].as_array().unwrap();
        assert_eq!(eig.len(), 12);
        assert!(
            eig.iter()
                .all(|e| e[0].as_f64().unwrap() < 0.0 && e.as_array().unwrap().len() == 2)
        );
        assert!(v["riccati_residual"].as_f64().unwrap() < 1e-9);
    }
    let v = json(&["gains", "--law", "dlqr", "--json"]);
    let subs = v["subsystems"].as_array().unwrap();
    let names: Vec<&str> = subs.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["x_theta", "y_phi", "z", "psi"]);
    let inputs: Vec<&str> = subs.iter().map(|s| s["input"].as_str().unwrap()).collect();
    assert_eq!(inputs, ["u3", "u2", "u1", "u4"]);
    for law in ["fl", "fl-paper"] {
        let v = json(&["gains", "--law", law, "--json"]);
        assert_eq!(v["attitude_gains"], serde_json::json!([10.0, 10.95]));
        assert_eq!(v["position_gains"], serde_json::json!([3.16, 4.04]));
        let unstable = v["eigenvalues"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e[0].as_f64().unwrap() > 0.0);
        assert_eq!(unstable, law == "fl-paper");
    }
}

#[test]
fn gains_agree_with_scipy() {
    // An independent CARE solver, and the hover model written out again from the ERRATA.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scipy_gains.py");
    let o = common::python_with(&["numpy", "scipy"])
        .arg(&script)
        .arg(env!("CARGO_BIN_EXE_hil"))
        .output()
        .expect("the tests' Python runs");
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("all gains agree with SciPy"));
}

/// Runs `hil args`, expects exit code 2 and every one of `names` in the message.
fn refused(args: &[&str], names: &[&str]) {
    let o = hil(args);
    assert_eq!(
        o.status.code(),
        Some(2),
        "hil {args:?} should exit 2: {}",
        stderr(&o)
    );
    let err = stderr(&o);
    for n in names {
        assert!(err.contains(n), "hil {args:?}: `{err}` does not name {n}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_configs_are_refused_with_the_key_named_and_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    for (i, (text, names)) in [
        ("[plant]\nmas = 1.0\n", &["mas", "unknown field"][..]),
        ("[plant]\nm = -1.0\n", &["plant.m", "> 0"]),
        ("[plant]\nix = 0\n", &["plant.ix"]),
        ("[plant]\niy = nan\n", &["plant.iy"]),
        ("[lqr]\nr = [0.1, 10.0, 0.0, 10.0]\n", &["lqr.r[2]"]),
        ("[dlqr.psi]\nr = -3\n", &["dlqr.psi.r"]),
        (
            "[fl]\nposition_gains = [3.16, -4.04]\n",
            &["fl.position_gains[1]"],
        ),
        (
            "[disturbance]\nmass_scale = -1\n",
            &["disturbance.mass_scale"],
        ),
        ("not toml at all", &["c8.toml", "line 1"]),
    ]
    .into_iter()
    .enumerate()
    {
        let cfg = write(dir.path(), &format!("c{i}.toml"), text);
        let cfg = cfg.to_str().unwrap();
        refused(&["sim", "--config", cfg], names);
        refused(&["gains", "--config", cfg], names);
    }
    refused(
        &["sim", "--config", "/nonexistent/x.toml"],
        &["/nonexistent/x.toml"],
    );
}

#[test]
fn bad_command_line_values_are_refused_with_the_option_named_and_exit_code_2() {
    refused(&["sim", "--law", "pid"], &["--law", "pid"]);
    refused(
        &["sim", "--control-rate", "300"],
        &["--control-rate", "--plant-rate"],
    );
    refused(&["sim", "--plant-rate", "0"], &["--plant-rate"]);
    refused(&["sim", "--duration", "-1"], &["--duration"]);
    refused(&["sim", "--duration", "abc"], &["--duration", "abc"]);
    refused(&["sim", "--decimate", "0"], &["--decimate"]);
    refused(
        &["sim", "--reference", "/nonexistent/ref.csv"],
        &["--reference", "/nonexistent/ref.csv"],
    );
    refused(&["sim", "--frobnicate"], &["--frobnicate"]);
    let dir = tempfile::tempdir().unwrap();
    let bad = write(
        dir.path(),
        "ref.csv",
        "t,x,y,z,psi\n0,0,0,0,0\n5,1,oops,1,0\n",
    );
    refused(
        &["sim", "--reference", bad.to_str().unwrap()],
        &["line 3", "`y`"],
    );
    let bad_log = write(dir.path(), "log.csv", "t,x\n1,2\n");
    refused(
        &["plot", bad_log.to_str().unwrap(), "--out", "x.png"],
        &["header"],
    );
}

#[test]
fn a_waypoint_file_is_flown() {
    let dir = tempfile::tempdir().unwrap();
    let wp = write(
        dir.path(),
        "wp.csv",
        "t,x,y,z,psi\n0,0,0,0,0\n5,1,0,1,0.3\n10,1,1,1,0\n",
    );
    let v = json(&[
        "sim",
        "--law",
        "fl",
        "--reference",
        wp.to_str().unwrap(),
        "--duration",
        "20",
        "--json",
    ]);
    assert_eq!(v["stable"], true);
    assert!(v["final_position_error_m"].as_f64().unwrap() < 1e-3);
}

#[test]
fn plot_draws_a_png_from_a_run_log_and_sim_plot_does_too() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.csv");
    let (fig1, fig2) = (dir.path().join("a.png"), dir.path().join("b.png"));
    let o = hil(&[
        "sim",
        "--duration",
        "3",
        "--out",
        log.to_str().unwrap(),
        "--plot",
        fig1.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = hil(&[
        "plot",
        log.to_str().unwrap(),
        "--out",
        fig2.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for fig in [fig1, fig2] {
        let bytes = std::fs::read(&fig).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 10_000);
    }
}

#[test]
fn every_subcommand_help_has_an_example() {
    let top = stdout(&hil(&["--help"]));
    let subs: Vec<&str> = top
        .split("Commands:")
        .nth(1)
        .expect("hil --help lists its commands")
        .lines()
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|s| *s != "help")
        .collect();
    assert!(subs.contains(&"clean"), "{top}");
    for sub in subs {
        let o = hil(&[sub, "--help"]);
        assert!(o.status.success());
        assert!(stdout(&o).contains("hil "), "{sub} --help has no example");
        assert!(
            stdout(&o).contains("Example"),
            "{sub} --help has no example"
        );
    }
}

/// `hil ARGS` with its stdout a pipe: closed before it writes (`closed_first`), or after one
/// byte was read (`| head -c 1`); its exit status and stderr.
fn with_stdout_closed(args: &[&str], closed_first: bool) -> (std::process::ExitStatus, String) {
    use std::io::Read;
    let (mut reader, writer) = std::io::pipe().unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hil"));
    cmd.args(args)
        .stdout(writer)
        .stderr(std::process::Stdio::piped());
    if closed_first {
        drop(reader);
        let o = cmd.output().unwrap();
        return (o.status, stderr(&o));
    }
    let mut child = cmd.spawn().unwrap();
    // The parent's copy of the write end went into `cmd`: drop it, or the pipe never closes.
    drop(cmd);
    let mut one = [0u8; 1];
    reader.read_exact(&mut one).unwrap();
    drop(reader);
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (child.wait().unwrap(), err)
}

#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    for args in [
        &["sim", "--json", "--duration", "1"][..],
        &["sim", "--duration", "1"],
        &["gains", "--law", "lqr", "--json"],
        &["gains", "--law", "fl"],
    ] {
        for closed_first in [true, false] {
            let (status, err) = with_stdout_closed(args, closed_first);
            assert!(
                !err.contains("panicked") && err.trim().is_empty(),
                "hil {args:?} (stdout closed first: {closed_first}) said: {err}"
            );
            assert!(
                status.success(),
                "hil {args:?} (stdout closed first: {closed_first}): {status}"
            );
        }
    }
}

#[test]
fn the_bridge_and_the_vehicle_refuse_the_options_they_do_not_use() {
    let bridge = [
        "bridge",
        "--link",
        "udp://127.0.0.1:9",
        "--peer-timeout",
        "0.2",
    ];
    let vehicle = [
        "vehicle",
        "--link",
        "udp-listen://127.0.0.1:0",
        "--peer-timeout",
        "0.2",
    ];
    // The bridge speaks its own wire: none of the plant's socket baselines (its `--transport`
    // is iceoryx2 or Zenoh, to the controller).
    for extra in [
        &["--transport", "udp"][..],
        &["--udp-port", "1"],
        &["--uds-dir", "/tmp"],
    ] {
        refused(&[&bridge[..], extra].concat(), &[extra[0]]);
    }
    // The vehicle speaks no iceoryx2 at all.
    for extra in [
        &["--transport", "udp"][..],
        &["--udp-port", "1"],
        &["--uds-dir", "/tmp"],
        &["--run-id", "x"],
        &["--iox2-prefix", "x"],
        &["--iox2-root", "/tmp/x/"],
    ] {
        refused(&[&vehicle[..], extra].concat(), &[extra[0]]);
    }
}
