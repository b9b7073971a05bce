//! An FMU in the plant's place, stepped open loop by `hil sim --fmu ... --controller none`:
//! checked against FMPy (independent, tests/peers/fmpy_open_loop.py) for FMUs that PythonFMU
//! (FMI 2.0) and PythonFMU3 (FMI 3.0) build here from examples/fmu/, and refused with a message
//! that names what is wrong where the FMU, its variables or a step are bad.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use common::{HIL, json_of, python_with};

const MODULES: [&str; 3] = ["pythonfmu", "pythonfmu3", "fmpy"];

/// The FMUs of these tests, built once per test process, and the libpython they need.
struct Fmus {
    pendulum2: PathBuf,
    pendulum3: PathBuf,
    faulty: PathBuf,
    libpython: String,
    _dir: tempfile::TempDir,
}

/// Builds the FMU of `script` with `tool` into `dir`: `name`, after the script's class.
fn build(dir: &Path, tool: &str, script: &str, extra: &[&str], name: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = python_with(&MODULES)
        .args(["-m", tool, "build", "-f"])
        .arg(root.join(script))
        .arg("-d")
        .arg(dir)
        .args(extra.iter().map(|e| root.join(e)))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{tool} build {script}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let fmu = dir.join(name);
    assert!(fmu.is_file(), "{tool} built no {name}");
    fmu
}

fn fmus() -> &'static Fmus {
    static FMUS: OnceLock<Fmus> = OnceLock::new();
    FMUS.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let pendulum2 = build(
            dir.path(),
            "pythonfmu",
            "examples/fmu/pendulum_fmi2.py",
            &["examples/fmu/pendulum.py"],
            "Pendulum.fmu",
        );
        let pendulum3 = build(
            dir.path(),
            "pythonfmu3",
            "examples/fmu/pendulum_fmi3.py",
            &["examples/fmu/pendulum.py"],
            "Pendulum3.fmu",
        );
        let faulty = build(
            dir.path(),
            "pythonfmu",
            "tests/peers/fmu_faulty.py",
            &[],
            "Faulty.fmu",
        );
        // The shared libpython of the tests' Python: the development name where the -dev
        // package gives it, else the runtime one every shared build has.
        let o = python_with(&MODULES)
            .args([
                "-c",
                "import os, sysconfig; d = sysconfig.get_config_var('LIBDIR') or ''; \
                 names = [sysconfig.get_config_var(k) for k in ('LDLIBRARY', 'INSTSONAME')]; \
                 print(next((os.path.join(d, n) for n in names if n and n.count('.so') \
                 and os.path.exists(os.path.join(d, n))), ''))",
            ])
            .output()
            .unwrap();
        let libpython = String::from_utf8(o.stdout).unwrap().trim().to_owned();
        assert!(
            !libpython.is_empty(),
            "the tests' Python has no shared libpython, which an FMU built by PythonFMU needs \
             in a host that is not Python: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        Fmus {
            pendulum2,
            pendulum3,
            faulty,
            libpython,
            _dir: dir,
        }
    })
}

fn sim(fmu: &Path, args: &[&str]) -> Output {
    Command::new(HIL)
        .args(["sim", "--fmu"])
        .arg(fmu)
        .args(["--fmu-preload", &fmus().libpython, "--controller", "none"])
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A CSV log: its header and its rows of numbers.
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

/// A torque input sampled at every plant step of 2 s at 1 kHz.
fn torque(dir: &Path) -> PathBuf {
    let path = dir.join("u.csv");
    let mut text = String::from("t,u\n");
    for k in 0..=2000 {
        let t = k as f64 / 1000.0;
        text.push_str(&format!("{t:?},{:?}\n", 0.5 * (3.0 * t).sin()));
    }
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn pendulums_of_fmi_2_and_3_open_loop_agree_with_fmpy_to_1e_12() {
    let dir = tempfile::tempdir().unwrap();
    let u = torque(dir.path());
    let mut logs = Vec::new();
    for (fmu, version) in [(&fmus().pendulum2, "2.0"), (&fmus().pendulum3, "3.0")] {
        let ours = dir.path().join(format!("ours-{version}.csv"));
        let o = sim(
            fmu,
            &[
                "--duration",
                "2",
                "--plant-rate",
                "1000",
                "--param",
                "l=0.8",
                "--input-csv",
                u.to_str().unwrap(),
                "--out",
                ours.to_str().unwrap(),
                "--json",
            ],
        );
        let summary = json_of(&o, "hil sim --fmu");
        assert_eq!(summary["fmi_version"], version);
        assert_eq!(summary["steps"], 2000);
        assert_eq!(summary["outputs"], serde_json::json!(["theta", "omega"]));
        assert_eq!(summary["inputs"], serde_json::json!(["u"]));

        let theirs = dir.path().join(format!("fmpy-{version}.csv"));
        let o = python_with(&MODULES)
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/fmpy_open_loop.py"))
            .arg(fmu)
            .args(["0.001", "2"])
            .arg(&u)
            .arg(&theirs)
            .arg("l=0.8")
            .output()
            .unwrap();
        assert!(o.status.success(), "FMPy: {}", stderr(&o));

        let (header, rows) = csv(&ours);
        assert_eq!(header, ["t", "theta", "omega", "u"]);
        let (fmpy_header, fmpy_rows) = csv(&theirs);
        assert_eq!(fmpy_header, ["t", "theta", "omega"]);
        assert_eq!(rows.len(), 2001);
        assert_eq!(rows.len(), fmpy_rows.len());
        let mut worst = 0.0f64;
        for (a, b) in rows.iter().zip(&fmpy_rows) {
            assert!((a[0] - b[0]).abs() < 1e-12, "t {} vs {}", a[0], b[0]);
            for i in 1..3 {
                worst = worst.max((a[i] - b[i]).abs());
            }
        }
        assert!(
            worst <= 1e-12,
            "FMI {version}: the largest difference from FMPy is {worst:e}"
        );
        // The pendulum moved: a comparison of two still models would prove nothing.
        let swing = rows.iter().map(|r| r[1]).fold(f64::MIN, f64::max)
            - rows.iter().map(|r| r[1]).fold(f64::MAX, f64::min);
        assert!(swing > 0.3, "the pendulum swung only {swing} rad");
        logs.push(ours);
    }
    // The same Python model behind FMI 2.0 and 3.0, stepped alike: the same bytes.
    common::assert_same_file(&logs[0], &logs[1]);
}

#[test]
fn without_an_input_table_the_inputs_hold_their_start_values() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("free.csv");
    let o = sim(
        &fmus().pendulum2,
        &[
            "--duration",
            "0.5",
            "--decimate",
            "10",
            "--out",
            log.to_str().unwrap(),
            "--json",
        ],
    );
    let summary = json_of(&o, "hil sim --fmu");
    assert_eq!(summary["steps"], 500);
    let (header, rows) = csv(&log);
    assert_eq!(header, ["t", "theta", "omega", "u"]);
    assert_eq!(rows.len(), 51);
    assert_eq!(rows[0][..2], [0.0, 0.3]);
    assert!(rows.iter().all(|r| r[3] == 0.0));
    assert_eq!(rows[50][0], 0.5);
}

#[test]
fn a_failing_step_ends_the_run_naming_the_call_and_the_log_stops_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("fail.csv");
    let o = sim(
        &fmus().faulty,
        &[
            "--duration",
            "1",
            "--param",
            "fail_at=0.5",
            "--out",
            log.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("fmi2DoStep at t = 0.5 s returned fmi2"),
        "{}",
        stderr(&o)
    );
    let (_, rows) = csv(&log);
    assert_eq!(rows.last().unwrap()[0], 0.5);
    assert_eq!(rows.len(), 501);
}

#[test]
fn a_nan_output_ends_the_run_naming_it_and_nothing_of_it_is_logged() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("nan.csv");
    let o = sim(
        &fmus().faulty,
        &[
            "--duration",
            "1",
            "--param",
            "nan_at=0.25",
            "--out",
            log.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("output `y` is NaN at t = 0.25"),
        "{}",
        stderr(&o)
    );
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(!text.contains("NaN"), "a NaN reached the log");
    // At init: refused before the run, as bad input.
    let o = sim(&fmus().faulty, &["--duration", "1", "--param", "nan_at=0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("output `y` is NaN after initialization"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_fmu_options_are_refused_at_start_naming_what_was_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let refused = |fmu: &Path, args: &[&str], needle: &str| {
        let o = sim(fmu, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    };
    let p = &fmus().pendulum2;
    refused(
        p,
        &["--param", "length=1"],
        "--param `length`: no such variable (it has: m, l, g, b, theta0)",
    );
    refused(
        p,
        &["--outputs", "theta,phi"],
        "--outputs `phi`: no such variable",
    );
    refused(
        p,
        &["--inputs", "theta"],
        "--inputs `theta` has causality output, not input",
    );
    refused(
        &fmus().faulty,
        &["--outputs", "label"],
        "`label` is of type String",
    );
    refused(
        p,
        &["--fmi-interface", "model-exchange"],
        "no Model Exchange interface",
    );
    let not_a_zip = dir.path().join("plant.fmu");
    std::fs::write(&not_a_zip, "hello").unwrap();
    refused(&not_a_zip, &[], "plant.fmu: not an FMU");
    refused(Path::new("/nonexistent/m.fmu"), &[], "/nonexistent/m.fmu");
    let table = dir.path().join("bad.csv");
    std::fs::write(&table, "t,torque\n0,1\n").unwrap();
    refused(
        p,
        &["--input-csv", table.to_str().unwrap()],
        "column `torque` is not an input of the model (its inputs: u)",
    );
    // Options of the quadrotor do not mix with a model of the user's.
    refused(p, &["--law", "fl"], "--law");
    // Without its libpython, a PythonFMU's library cannot load: told how to fix it.
    let o = Command::new(HIL)
        .args(["sim", "--controller", "none", "--fmu"])
        .arg(p)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("give --fmu-preload"), "{}", stderr(&o));
    // A closed loop on an FMU is not built yet: said, not guessed.
    let o = Command::new(HIL)
        .args(["sim", "--fmu-preload", &fmus().libpython, "--fmu"])
        .arg(p)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--controller none"), "{}", stderr(&o));
}

#[test]
fn our_quadrotor_exported_as_fmi_3_and_2_validates_and_fmpy_and_the_rig_reproduce_hil_sim() {
    let dir = tempfile::tempdir().unwrap();
    // The paper's flight under LQR, the reference run.
    let sim = common::sim_log(dir.path(), "sim.csv", &["--law", "lqr", "--duration", "30"]);
    let library = common::built("hil-quadrotor-fmu-library", "libquadrotor_fmu.so");
    for version in ["3", "2"] {
        fmpy_reproduces(dir.path(), &sim, &library, version);
    }
}

fn fmpy_reproduces(dir: &Path, sim: &Path, library: &Path, version: &str) {
    let fmu = dir.join(format!("quadrotor{version}.fmu"));
    let o = Command::new(HIL)
        .args(["fmu", "export", "--fmi-version", version, "--out"])
        .arg(&fmu)
        .arg("--library")
        .arg(library)
        .output()
        .unwrap();
    assert!(o.status.success(), "hil fmu export: {}", stderr(&o));
    let o = python_with(&MODULES)
        .args([
            "-c",
            "import sys; from fmpy.validation import validate_fmu; p = validate_fmu(sys.argv[1]); print(p); sys.exit(1 if p else 0)",
        ])
        .arg(&fmu)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "FMPy finds the model description invalid: {}{}",
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );

    // FMPy steps it with the rotor speeds the sim applied, row by row.
    let (header, rows) = csv(sim);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    // Each row's time as FMPy computes its communication points (k · 0.001, where the log has
    // k / 1000): FMPy interpolates the inputs at its own times, and an ulp between the two
    // would mix two steps' speeds.
    let mut inputs = String::from("t,w1,w2,w3,w4\n");
    for (k, r) in rows.iter().enumerate() {
        let w: Vec<String> = ["w1", "w2", "w3", "w4"]
            .iter()
            .map(|n| format!("{:?}", r[col(n)]))
            .collect();
        inputs.push_str(&format!("{:?},{}\n", k as f64 * 0.001, w.join(",")));
    }
    let inputs_csv = dir.join("w.csv");
    std::fs::write(&inputs_csv, inputs).unwrap();
    let theirs = dir.join(format!("fmpy{version}.csv"));
    let o = python_with(&MODULES)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/fmpy_open_loop.py"))
        .arg(&fmu)
        .args(["0.001", "30"])
        .arg(&inputs_csv)
        .arg(&theirs)
        .output()
        .unwrap();
    assert!(o.status.success(), "FMPy: {}", stderr(&o));
    let (fmpy_header, fmpy_rows) = csv(&theirs);
    assert_eq!(fmpy_rows.len(), rows.len());
    let names = [
        "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi",
    ];
    let mut worst = [0.0f64; 12];
    for (ours, fmpy) in rows.iter().zip(&fmpy_rows) {
        assert!(
            (ours[0] - fmpy[0]).abs() < 1e-9,
            "t {} vs {}",
            ours[0],
            fmpy[0]
        );
        for (i, n) in names.iter().enumerate() {
            let j = fmpy_header.iter().position(|h| h == n).unwrap();
            worst[i] = worst[i].max((ours[col(n)] - fmpy[j]).abs());
        }
    }
    let position = worst[..3].iter().cloned().fold(0.0, f64::max);
    assert!(
        position <= 1e-12,
        "positions differ by up to {position:e} m: {worst:?}"
    );
    let all = worst.iter().cloned().fold(0.0, f64::max);
    assert!(
        all <= 1e-12,
        "the states differ by up to {all:e}: {worst:?}"
    );
    // And the rig's own loader, stepping the exported plant as any FMU, gives the same states.
    let rig = dir.join(format!("rig{version}.csv"));
    let o = Command::new(HIL)
        .args(["sim", "--controller", "none", "--duration", "30", "--fmu"])
        .arg(&fmu)
        .arg("--input-csv")
        .arg(&inputs_csv)
        .arg("--out")
        .arg(&rig)
        .output()
        .unwrap();
    assert!(o.status.success(), "hil sim --fmu: {}", stderr(&o));
    let (rig_header, rig_rows) = csv(&rig);
    assert_eq!(rig_rows.len(), rows.len());
    for (k, (ours, again)) in rows.iter().zip(&rig_rows).enumerate() {
        for n in names {
            let j = rig_header.iter().position(|h| h == n).unwrap();
            assert_eq!(ours[col(n)], again[j], "FMI {version}: {n} at row {k}");
        }
    }
    // The flight went somewhere: the paper's waypoint (0.5, 1, 1) was nearly reached.
    let far = rows.iter().map(|r| r[col("y")]).fold(f64::MIN, f64::max);
    assert!(far > 0.9, "the flight reached only y = {far}");
    eprintln!("FMI {version}: FMPy vs hil sim, largest difference per state: {worst:?}");
}

/// Where the examples' controllers balance the pendulum: upright (π from hanging), its unstable
/// equilibrium; and where the flights start it, 0.3 rad from there (the FMUs' `theta0`).
const THETA_REF: f64 = std::f64::consts::PI;
const THETA0: &str = "theta0=2.8415926535897933";

/// The Rust controller of examples/fmu/pendulum-lqr, as a `--controller-cmd`.
fn rust_controller() -> String {
    common::built("hil-pendulum-lqr", "pendulum-lqr")
        .display()
        .to_string()
}

/// The Python controller of examples/fmu/pendulum_lqr.py (hilrig), as a `--controller-cmd`.
fn python_controller() -> String {
    let py = common::python_program(&["hilrig", "numpy"]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/fmu/pendulum_lqr.py");
    format!("{py} {}", script.display())
}

/// `hil run --fmu FMU` flown by `controller` for `duration` s, its plant's log at `out`: the
/// JSON report.
fn run_model(
    fmu: &Path,
    controller: &str,
    sync: &str,
    duration: &str,
    out: &Path,
) -> serde_json::Value {
    let d = common::Domain::new();
    let o = d
        .hil(
            "run",
            &[
                "--fmu",
                fmu.to_str().unwrap(),
                "--fmu-preload",
                &fmus().libpython,
                "--param",
                THETA0,
                "--sync",
                sync,
                "--duration",
                duration,
                "--controller-cmd",
                controller,
                "--out",
                out.to_str().unwrap(),
                "--json",
            ],
        )
        .output()
        .unwrap();
    let v = json_of(&o, &format!("hil run --fmu ({sync}, {controller})"));
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    v
}

/// The `t` column and the inputs' columns of a model's run log, as an `--input-csv`.
fn inputs_of(log: &Path, inputs: &[&str], to: &Path) {
    let text = std::fs::read_to_string(log).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cols: Vec<usize> = std::iter::once(0)
        .chain(
            inputs
                .iter()
                .map(|n| header.iter().position(|h| h == n).unwrap()),
        )
        .collect();
    let mut out = String::new();
    for line in std::iter::once(header.join(",").as_str()).chain(lines) {
        let f: Vec<&str> = line.split(',').collect();
        let row: Vec<&str> = cols.iter().map(|&i| f[i]).collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    std::fs::write(to, out).unwrap();
}

#[test]
fn pythonfmu_pendulums_fly_in_lockstep_under_rust_and_python_controllers_as_hil_sim_steps_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut logs = Vec::new();
    for (fmu, controller, name) in [
        (&fmus().pendulum2, rust_controller(), "fmi2-rust"),
        (&fmus().pendulum3, python_controller(), "fmi3-python"),
        (&fmus().pendulum2, python_controller(), "fmi2-python"),
        (&fmus().pendulum3, rust_controller(), "fmi3-rust"),
    ] {
        let log = dir.path().join(format!("{name}.csv"));
        let v = run_model(fmu, &controller, "lockstep", "3", &log);
        let plant = &v["processes"]["plant"];
        assert_eq!(v["steps"], 3000, "{name}");
        // Lockstep at one rate: every step's Signals asked for and answered, none refused.
        assert_eq!(v["commands_applied"], 3001, "{name}");
        assert_eq!(plant["rejected_samples"], 0, "{name}");
        assert_eq!(
            v["processes"]["controller"]["rejected_samples"], 0,
            "{name}"
        );
        let theta = v["final_outputs"][0].as_f64().unwrap();
        assert!(
            (theta - THETA_REF).abs() < 1e-3,
            "{name}: the pendulum ended at {theta} rad, not balanced at {THETA_REF}"
        );

        // The same model open loop in one process, given the inputs the controller gave: the
        // same log, byte for byte.
        let u = dir.path().join(format!("{name}-u.csv"));
        inputs_of(&log, &["u"], &u);
        let replay = dir.path().join(format!("{name}-sim.csv"));
        let o = sim(
            fmu,
            &[
                "--duration",
                "3",
                "--param",
                THETA0,
                "--input-csv",
                u.to_str().unwrap(),
                "--out",
                replay.to_str().unwrap(),
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        common::assert_same_file(&log, &replay);
        logs.push(log);
    }
    // One law in two languages (each solving its own Riccati equation) on one model behind FMI
    // 2.0 and 3.0: the same flight, to rounding; one language on both FMI versions: the same
    // bytes.
    let (_, first) = csv(&logs[0]);
    for other in &logs[1..] {
        let (_, b) = csv(other);
        assert_eq!(first.len(), b.len());
        let worst = first
            .iter()
            .zip(&b)
            .flat_map(|(p, q)| p.iter().zip(q).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-9,
            "{} and {} differ by {worst:e}",
            logs[0].display(),
            other.display()
        );
    }
    common::assert_same_file(&logs[0], &logs[3]);
    common::assert_same_file(&logs[1], &logs[2]);
}

#[test]
fn pythonfmu_pendulums_fly_free_under_rust_and_python_controllers() {
    let dir = tempfile::tempdir().unwrap();
    for (fmu, controller, name) in [
        (&fmus().pendulum3, rust_controller(), "fmi3-rust"),
        (&fmus().pendulum2, python_controller(), "fmi2-python"),
        (&fmus().pendulum2, rust_controller(), "fmi2-rust"),
        (&fmus().pendulum3, python_controller(), "fmi3-python"),
    ] {
        let log = dir.path().join(format!("{name}.csv"));
        let v = run_model(fmu, &controller, "free", "5", &log);
        let plant = &v["processes"]["plant"];
        assert_eq!(plant["ended"], "completed", "{name}");
        assert_eq!(v["steps"], 5000, "{name}");
        assert!(v["commands_applied"].as_u64().unwrap() > 0, "{name}");
        // Every step is in the log, in order, whatever the machine's load did to the loops.
        let (header, rows) = csv(&log);
        assert_eq!(header, ["t", "theta", "omega", "u"]);
        assert_eq!(rows.len(), 5001, "{name}");
        assert!(rows.windows(2).all(|w| w[1][0] > w[0][0]));
        let theta = v["final_outputs"][0].as_f64().unwrap();
        assert!(
            (theta - THETA_REF).abs() < 0.05,
            "{name}: the pendulum ended at {theta} rad, not balanced at {THETA_REF} (started 0.3 \
             rad away)"
        );
    }
}

#[test]
fn a_controller_told_other_signal_names_is_refused_on_its_first_sample_and_never_flies_it() {
    // Built before the plant starts: a build can outlast the plant's wait for its controller.
    let controller = rust_controller();
    let d = common::Domain::new();
    let plant = d.spawn(
        "plant",
        &[
            "--fmu",
            fmus().pendulum2.to_str().unwrap(),
            "--fmu-preload",
            &fmus().libpython,
            "--sync",
            "lockstep",
            "--cmd-timeout",
            "2",
            "--duration",
            "1",
        ],
    );
    let events = common::Events::new();
    let mut ctl = Command::new(controller);
    ctl.args(d.args())
        .args(events.args())
        .args([
            "--sync",
            "lockstep",
            "--duration",
            "1",
            "--peer-timeout",
            "4",
        ])
        // The model's names in the other order: another layout.
        .env("HIL_MODEL_OUTPUTS", "omega,theta")
        .env("HIL_MODEL_INPUTS", "u");
    let c = ctl.output().unwrap();
    let p = plant.wait_with_output().unwrap();
    assert_eq!(p.status.code(), Some(1), "{}", stderr(&p));
    assert!(
        stderr(&p).contains("no answer to Signals 0"),
        "{}",
        stderr(&p)
    );
    assert!(!c.status.success());
    let rejected = events.named("rejected");
    assert!(!rejected.is_empty(), "{}", events.dump());
    let why = format!("{:?}", rejected[0].kind);
    assert!(why.contains("other names"), "{why}");
}

#[test]
fn a_model_run_refuses_what_it_cannot_fly_before_any_process_starts() {
    let fmu = fmus().pendulum2.to_str().unwrap();
    let pre = fmus().libpython.as_str();
    for (args, named) in [
        (
            vec!["run", "--fmu", fmu, "--fmu-preload", pre],
            "give --controller-cmd",
        ),
        (
            vec![
                "run",
                "--fmu",
                fmu,
                "--fmu-preload",
                pre,
                "--sync",
                "triggered",
                "--controller-cmd",
                "true",
            ],
            "--sync triggered is not built for a model",
        ),
        (
            vec![
                "run",
                "--fmu",
                fmu,
                "--fmu-preload",
                pre,
                "--outputs",
                "phi",
                "--controller-cmd",
                "true",
            ],
            "phi",
        ),
        (
            vec![
                "plant",
                "--fmu",
                fmu,
                "--fmu-preload",
                pre,
                "--sync",
                "triggered",
            ],
            "--sync triggered",
        ),
    ] {
        let o = Command::new(HIL).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(named), "{args:?}: {}", stderr(&o));
    }
    // The model's names as a controller learns them, and the hash every Signals carries.
    let o = Command::new(HIL)
        .args(["contract", "--json", "--fmu", fmu, "--fmu-preload", pre])
        .output()
        .unwrap();
    let c = json_of(&o, "hil contract --fmu");
    assert_eq!(
        c["signals"]["outputs"],
        serde_json::json!(["theta", "omega"])
    );
    assert_eq!(c["signals"]["env"]["HIL_MODEL_INPUTS"], "u");
    assert_eq!(
        c["signals"]["layout"].as_u64(),
        Some(hil_link::signals::layout_hash(&["theta", "omega"], &["u"]))
    );
    assert_eq!(c["messages"]["Signals"]["size"], 472);
}

/// tests/peers/model_constant.py (hilrig), as a `--controller-cmd`: every input at 0.1.
fn constant_controller() -> String {
    let py = common::python_program(&["hilrig"]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/model_constant.py");
    format!("{py} {}", script.display())
}

/// `hil run --fmu` of the faulty FMU (output `y`) with `params`, lockstep for 1 s.
fn run_faulty(d: &common::Domain, params: &[&str], log: &Path) -> Output {
    let mut args = vec![
        "--fmu",
        fmus().faulty.to_str().unwrap(),
        "--fmu-preload",
        &fmus().libpython,
        "--outputs",
        "y",
        "--sync",
        "lockstep",
        "--duration",
        "1",
        "--out",
        log.to_str().unwrap(),
    ];
    for p in params {
        args.extend(["--param", p]);
    }
    let ctl = constant_controller();
    args.extend(["--controller-cmd", &ctl]);
    d.hil("run", &args).output().unwrap()
}

#[test]
fn a_failing_step_in_flight_ends_the_run_naming_the_call_and_the_log_stops_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = common::Domain::new();
    let log = dir.path().join("fail.csv");
    let o = run_faulty(&d, &["fail_at=0.5"], &log);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("fmi2DoStep at t = 0.5 s returned fmi2"),
        "{}",
        stderr(&o)
    );
    // The rows the open loop keeps: up to the step that failed, none of it.
    let (header, rows) = csv(&log);
    assert_eq!(header, ["t", "y", "u"]);
    assert_eq!(rows.last().unwrap()[0], 0.5);
    assert_eq!(rows.len(), 501);
    // Answers came and were applied: y integrates u = 0.1.
    assert!((rows[500][1] - 0.05).abs() < 1e-9, "y = {}", rows[500][1]);
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn an_fmu_that_crashes_its_process_ends_the_run_as_a_killed_plant_and_hil_clean_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = common::Domain::new();
    let log = dir.path().join("crash.csv");
    let o = run_faulty(&d, &["crash_at=0.3"], &log);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the plant process failed (killed by signal 11"),
        "{}",
        stderr(&o)
    );
    let o = d.hil("clean", &[]).output().unwrap();
    assert!(o.status.success(), "hil clean: {}", stderr(&o));
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn hil_bench_measures_a_model_s_cases_beside_the_quadrotor_s() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let d = common::Domain::new();
    let o = Command::new(HIL)
        .args([
            "bench",
            "--quick",
            "--laws",
            "lqr",
            "--syncs",
            "lockstep,free",
            "--waits",
            "sleep",
            "--baselines",
            "none",
            "--iox2-prefix",
            d.prefix(),
            "--fmu",
        ])
        .arg(&fmus().pendulum2)
        .args([
            "--fmu-preload",
            &fmus().libpython,
            "--param",
            THETA0,
            "--controller-cmd",
            &rust_controller(),
        ])
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let case = |name: &str| {
        v["cases"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == name)
            .unwrap_or_else(|| panic!("no case {name}: {v}"))
            .clone()
    };
    for name in [
        "lqr/lockstep/sleep/iceoryx2",
        "external@Pendulum/lockstep/sleep/iceoryx2",
    ] {
        let c = case(name);
        assert!(c["error"].is_null(), "{name}: {}", c["error"]);
        // Lockstep, 2 s at 1 kHz: every step measured, nothing refused or lost.
        assert_eq!(c["plant_steps"], 2000, "{name}");
        assert_eq!(c["latency_ns"]["count"], 2001, "{name}");
        assert_eq!(c["rejected_samples"], 0, "{name}");
        assert_eq!(c["dropped_samples"], 0, "{name}");
        assert!(c["plant_step_ns"]["count"].as_u64().unwrap() > 0, "{name}");
    }
    let free = case("external@Pendulum/free/sleep/iceoryx2");
    assert!(free["error"].is_null(), "{}", free["error"]);
    assert_eq!(free["model"], "Pendulum");
    assert!(free["latency_ns"]["count"].as_u64().unwrap() > 0);
}

#[test]
fn a_controller_fmu_flies_a_model_fmu_its_signals_wired_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let ctl = build(
        dir.path(),
        "pythonfmu3",
        "examples/fmu/pendulum_lqr_fmi3.py",
        &["examples/fmu/pendulum.py"],
        "PendulumLqr.fmu",
    );
    for sync in ["lockstep", "free"] {
        let d = common::Domain::new();
        let log = dir.path().join(format!("{sync}.csv"));
        let o = d
            .hil(
                "run",
                &[
                    "--fmu",
                    fmus().pendulum2.to_str().unwrap(),
                    "--controller-fmu",
                    ctl.to_str().unwrap(),
                    "--fmu-preload",
                    &fmus().libpython,
                    "--param",
                    THETA0,
                    "--sync",
                    sync,
                    "--duration",
                    "3",
                    "--out",
                    log.to_str().unwrap(),
                    "--json",
                ],
            )
            .output()
            .unwrap();
        let v = json_of(&o, &format!("hil run --controller-fmu ({sync})"));
        assert_eq!(v["law"], "PendulumLqr", "{sync}");
        assert_eq!(v["processes"]["plant"]["ended"], "completed", "{sync}");
        let theta = v["final_outputs"][0].as_f64().unwrap();
        let tol = if sync == "lockstep" { 1e-3 } else { 0.05 };
        assert!(
            (theta - THETA_REF).abs() < tol,
            "{sync}: the pendulum ended at {theta} rad, not balanced at {THETA_REF}"
        );
        if sync == "lockstep" {
            assert_eq!(v["commands_applied"], 3001);
        }
        assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    }
    // A controller FMU whose inputs the plant does not have is refused at start, naming them.
    let d = common::Domain::new();
    let o = d
        .hil(
            "controller",
            &[
                "--fmu",
                ctl.to_str().unwrap(),
                "--fmu-preload",
                &fmus().libpython,
                "--model-outputs",
                "x,v",
                "--model-inputs",
                "u",
            ],
        )
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the controller's input `theta` is none of the plant's outputs (x, v)"),
        "{}",
        stderr(&o)
    );
}

/// K of the pendulum's LQR as examples/fmu/pendulum_lqr.py solves it (numpy: the Hamiltonian's
/// stable subspace, then Newton-Kleinman steps), printed with repr().
const PYTHON_K: [f64; 2] = [16.04317871108199, 2.905260280831095];

#[test]
fn a_c_controller_holds_the_pendulum_in_lockstep_and_free_reading_its_signals_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let exe = common::cc_against_ffi(&root.join("examples/c/pendulum.c"), dir.path());

    // The closed-form Riccati solution of the C example is numpy's, to rounding.
    let o = Command::new(&exe).arg("--gains").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let k: Vec<f64> = String::from_utf8(o.stdout)
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(k.len(), 2);
    for (c, py) in k.iter().zip(PYTHON_K) {
        assert!(
            (c - py).abs() < 1e-12,
            "the C example's K {k:?}, Python's {PYTHON_K:?}"
        );
    }

    let controller = exe.display().to_string();
    let log = dir.path().join("c-lockstep.csv");
    let v = run_model(&fmus().pendulum3, &controller, "lockstep", "3", &log);
    let plant = &v["processes"]["plant"];
    assert_eq!(v["steps"], 3000);
    // Lockstep at one rate: every step's Signals asked for and answered, none refused.
    assert_eq!(v["commands_applied"], 3001);
    assert_eq!(plant["rejected_samples"], 0);
    let theta_lockstep = v["final_outputs"][0].as_f64().unwrap();
    assert!(
        (theta_lockstep - THETA_REF).abs() < 1e-3,
        "C, lockstep: the pendulum ended at {theta_lockstep} rad, not balanced at {THETA_REF}"
    );
    // The same law in Rust on the same model: the same flight, to rounding.
    let rust_log = dir.path().join("rust-lockstep.csv");
    run_model(
        &fmus().pendulum3,
        &rust_controller(),
        "lockstep",
        "3",
        &rust_log,
    );
    let (header, a) = csv(&log);
    let (_, b) = csv(&rust_log);
    assert_eq!(header, ["t", "theta", "omega", "u"]);
    assert_eq!((a.len(), b.len()), (3001, 3001));
    let worst = a
        .iter()
        .zip(&b)
        .flat_map(|(p, q)| p.iter().zip(q).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-9,
        "the C and the Rust flights differ by {worst:e}"
    );

    let log = dir.path().join("c-free.csv");
    let v = run_model(&fmus().pendulum3, &controller, "free", "5", &log);
    let plant = &v["processes"]["plant"];
    assert_eq!(plant["ended"], "completed");
    assert_eq!(v["steps"], 5000);
    assert!(v["commands_applied"].as_u64().unwrap() > 0);
    assert_eq!(plant["rejected_samples"], 0);
    let theta = v["final_outputs"][0].as_f64().unwrap();
    assert!(
        (theta - THETA_REF).abs() < 0.05,
        "C, free: the pendulum ended at {theta} rad, not balanced at {THETA_REF} (started 0.3 rad \
         away)"
    );
    eprintln!(
        "C: K {k:?}; lockstep ended at {theta_lockstep} rad ({:e} from the Rust flight); free \
         at {theta} rad, {} inputs applied",
        worst, v["commands_applied"]
    );
}

#[test]
fn the_c_header_s_signals_are_the_contract_s() {
    let d = common::Domain::new();
    let c = common::json_of(
        &d.hil("contract", &["--json"]).output().unwrap(),
        "hil contract --json",
    );
    let dir = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/signals_mirror.c");
    let exe = common::cc_against_ffi(&src, dir.path());
    let h = common::json_of(&Command::new(&exe).output().unwrap(), "the C mirror");
    let mut want = c["messages"]["Signals"].clone();
    for f in want["fields"].as_array_mut().unwrap() {
        f.as_object_mut().unwrap().remove("unit");
    }
    assert_eq!(h["Signals"]["size"], want["size"]);
    assert_eq!(h["Signals"]["align"], want["align"]);
    assert_eq!(h["Signals"]["fields"], want["fields"]);
    let values = want["fields"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["name"] == "values")
        .unwrap();
    assert_eq!(h["max_signals"], values["count"]);
}

#[test]
fn a_c_controller_told_other_signal_names_refuses_and_counts_every_sample_and_says_why() {
    let d = common::Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let exe = common::cc_against_ffi(&root.join("examples/c/pendulum.c"), dir.path());
    let plant = d.spawn(
        "plant",
        &[
            "--run-id",
            "cnames",
            "--fmu",
            fmus().pendulum2.to_str().unwrap(),
            "--fmu-preload",
            &fmus().libpython,
            "--sync",
            "lockstep",
            "--cmd-timeout",
            "2",
            "--duration",
            "1",
        ],
    );
    let mut ctl = Command::new(&exe);
    for (k, v) in common::run_env(&d, "cnames", "lockstep", "sleep", "1") {
        ctl.env(k, v);
    }
    // The model's names in the other order: another layout.
    let c = ctl
        .env("HIL_MODEL_OUTPUTS", "omega,theta")
        .env("HIL_MODEL_INPUTS", "u")
        .env("HIL_PEER_TIMEOUT", "3")
        .output()
        .unwrap();
    let p = plant.wait_with_output().unwrap();
    assert_eq!(p.status.code(), Some(1), "{}", stderr(&p));
    assert!(
        stderr(&p).contains("no answer to Signals 0"),
        "{}",
        stderr(&p)
    );
    // The C controller never answered: it refused and counted each sample, naming both hashes.
    assert_eq!(c.status.code(), Some(1), "{}", stderr(&c));
    let err = stderr(&c);
    let at = err
        .find(" refused (the last: ")
        .unwrap_or_else(|| panic!("no refusals told: {err}"));
    let refused: u64 = err[..at].rsplit(' ').next().unwrap().parse().unwrap();
    assert!(refused >= 1, "{err}");
    eprintln!("C, told other names: {err}");
    for needle in [
        "Signals of other names: layout 0x",
        "where this link's names (outputs omega,theta; inputs u) hash to 0x",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}
