//! Bad input, exhaustively: every key of `configs/example.toml` and every option of every
//! subcommand (read from its `--help`), given a wrong type, an out-of-range value or an unknown
//! name, is refused with exit code 2 and a message that names the key or the option; never a
//! panic, never a hang (every child is killed after [`LIMIT`], and that is a failure).
//!
//! Each table below is checked for being complete: a key added to the example, or an option
//! added to a subcommand, without a line here fails the test until it gets one.

mod common;

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::{Domain, HIL, in_default_folder, in_shm, test_prefixes};
use toml::{Table, Value};

/// The longest any one invocation may take before it is killed (and the case failed).
const LIMIT: Duration = Duration::from_secs(20);

// ---------------------------------------------------------------------------------------------
// Running many invocations at once, and judging them.

enum Expect {
    /// Exit code 2, no panic, and the message names every one of these.
    Refused(Vec<String>),
    /// Exit code 0.
    Accepted,
    /// Valid input to a process that waits for a peer that never comes: anything but a refusal.
    NotRefused,
    /// A finite but extreme value: flown (exit 0) or refused (exit 2) with a message that names
    /// every one of these (the key the user wrote, not one derived from it); never a panic or
    /// exit 1.
    FlownOrRefused(Vec<String>),
}

struct Case {
    /// What kind of bad input this is, for the tally.
    kind: &'static str,
    /// The bad input, for the failure message.
    what: String,
    args: Vec<String>,
    expect: Expect,
    /// Keeps the invocation's iceoryx2 folder alive until it has run.
    _domain: Option<Domain>,
}

struct Outcome {
    code: Option<i32>,
    stderr: String,
    timed_out: bool,
}

/// Runs `hil args` in `cwd` and its own process group, killed with all its children after
/// [`LIMIT`].
fn run_hil(args: &[String], cwd: &Path) -> Outcome {
    let mut child = Command::new(HIL)
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("hil starts");
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = err.read_to_end(&mut buf);
        buf
    });
    let deadline = Instant::now() + LIMIT;
    let mut timed_out = false;
    let status = loop {
        match child.try_wait().expect("wait") {
            Some(status) => break status,
            None if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
            None => {
                timed_out = true;
                // Safety: kill(2) of the process group this test made for its own child.
                unsafe {
                    libc::kill(-(child.id() as i32), libc::SIGKILL);
                }
                break child.wait().expect("wait");
            }
        }
    };
    let stderr = String::from_utf8_lossy(&reader.join().unwrap()).into_owned();
    Outcome {
        code: status.code(),
        stderr,
        timed_out,
    }
}

fn shell_words(args: &[String]) -> String {
    args.iter()
        .map(|a| {
            if a.is_empty() || a.contains([' ', '"', '\'']) {
                format!("{a:?}")
            } else {
                a.clone()
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn judge(case: &Case, o: &Outcome) -> Result<(), String> {
    let err = &o.stderr;
    let fail = |why: String| {
        Err(format!(
            "hil {} [{}: {}]: {why}\n    stderr: {}",
            shell_words(&case.args),
            case.kind,
            case.what,
            err.trim_end().replace('\n', "\n            ")
        ))
    };
    if o.timed_out {
        return fail(format!("still running after {LIMIT:?}: killed"));
    }
    if o.code == Some(101) || err.contains("panicked") {
        return fail(format!("panicked (exit {:?})", o.code));
    }
    match &case.expect {
        Expect::Refused(_) if o.code != Some(2) => fail(format!("exit {:?}, expected 2", o.code)),
        Expect::Refused(_) if !err.contains("error") => fail("refused with no message".into()),
        Expect::Refused(names) if !names.iter().all(|n| err.contains(n.as_str())) => {
            fail(format!("the message does not name {names:?}"))
        }
        Expect::Accepted if o.code != Some(0) => fail(format!("exit {:?}, expected 0", o.code)),
        Expect::NotRefused if o.code == Some(2) => fail("valid input refused".into()),
        Expect::FlownOrRefused(_) if !matches!(o.code, Some(0 | 2)) => fail(format!(
            "exit {:?}, expected 0 (flown) or 2 (refused)",
            o.code
        )),
        Expect::FlownOrRefused(names)
            if o.code == Some(2) && !names.iter().all(|n| err.contains(n.as_str())) =>
        {
            fail(format!("refused, but the message does not name {names:?}"))
        }
        _ => Ok(()),
    }
}

/// Runs every case in `cwd`, a few at a time, and fails with every case that went wrong.
fn run_all(title: &str, cwd: &Path, cases: Vec<Case>) {
    let total = cases.len();
    let queue = Mutex::new(cases.into_iter().collect::<VecDeque<_>>());
    let results: Mutex<Vec<(&'static str, Result<(), String>)>> = Mutex::new(Vec::new());
    let workers = std::thread::available_parallelism()
        .map_or(2, |n| n.get() * 2)
        .min(8);
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let Some(case) = queue.lock().unwrap().pop_front() else {
                        break;
                    };
                    let outcome = run_hil(&case.args, cwd);
                    let verdict = judge(&case, &outcome);
                    results.lock().unwrap().push((case.kind, verdict));
                }
            });
        }
    });
    let results = results.into_inner().unwrap();
    let mut tally: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    let mut failures = Vec::new();
    for (kind, verdict) in results {
        let t = tally.entry(kind).or_default();
        t.0 += 1;
        match verdict {
            Ok(()) => t.1 += 1,
            Err(e) => failures.push(e),
        }
    }
    println!("{title}: {total} invocations");
    for (kind, (tried, ok)) in &tally {
        println!("  {kind:<40} {ok:>4} of {tried:>4} as expected");
    }
    failures.sort();
    assert!(
        failures.is_empty(),
        "{title}: {} of {total} invocations went wrong:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// Files and folders for the path options, and a valid run log for `hil plot`.
struct Fixture {
    dir: tempfile::TempDir,
}

impl Fixture {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("plain.txt"), "not a folder\n").unwrap();
        std::fs::create_dir(dir.path().join("a_folder")).unwrap();
        Self { dir }
    }
    fn path(&self, name: &str) -> String {
        self.dir.path().join(name).display().to_string()
    }
    /// An existing regular file.
    fn file(&self) -> String {
        self.path("plain.txt")
    }
    /// An existing folder.
    fn folder(&self) -> String {
        self.path("a_folder")
    }
    /// A path whose folder does not exist.
    fn missing(&self, name: &str) -> String {
        self.path(&format!("no_such_folder/{name}"))
    }
}

// ---------------------------------------------------------------------------------------------
// 1. Every key of configs/example.toml.

/// What a configuration key accepts; the test gives it everything else.
#[derive(Debug, Clone, Copy)]
enum Accepts {
    /// A finite number > 0.
    Positive,
    /// A finite number >= 0.
    NonNegative,
    /// Any finite number.
    Finite,
    /// One of these strings.
    OneOf(&'static [&'static str]),
    /// true or false.
    Bool,
    /// A whole number >= 0, at most this.
    Whole(i64),
}

/// Every key's domain. A key of the example that is not here fails the test.
fn accepts(path: &str) -> Option<Accepts> {
    use Accepts::*;
    let (table, key) = path.rsplit_once('.')?;
    Some(match (table, key) {
        ("plant", "j_tp" | "motor_tau") => NonNegative,
        ("plant", "ground") => Bool,
        ("plant", "m" | "ix" | "iy" | "iz" | "b" | "d" | "l" | "g" | "omega_max") => Positive,
        ("disturbance", "force") => Finite,
        ("disturbance", "force_t0" | "gust" | "noise") => NonNegative,
        ("disturbance", "mass_scale" | "inertia_scale" | "gust_tau") => Positive,
        ("disturbance", "delay_steps") => Whole(100_000),
        ("disturbance", "seed") => Whole(i64::MAX),
        ("lqr" | "lqi", "q") => NonNegative,
        ("lqr" | "lqi", "r") => Positive,
        ("dlqr.x_theta" | "dlqr.y_phi" | "dlqr.z" | "dlqr.psi", "q") => NonNegative,
        ("dlqr.x_theta" | "dlqr.y_phi" | "dlqr.z" | "dlqr.psi", "r") => Positive,
        ("fl", "design") => OneOf(&["table", "lqr"]),
        ("fl", "attitude_gains" | "position_gains" | "attitude_r" | "position_r") => Positive,
        ("fl", "attitude_q" | "position_q") => NonNegative,
        _ => return None,
    })
}

/// The law that uses a key, so that an extreme value reaches its design.
fn law_for(path: &str) -> &'static str {
    if path.starts_with("dlqr") {
        "dlqr"
    } else if path.starts_with("lqi") {
        "lqi"
    } else if path.starts_with("fl") {
        "fl"
    } else {
        "lqr"
    }
}

/// The laws an extreme value is flown with: the plant's and the disturbance's keys reach every
/// design, a law's weights only their own.
fn extreme_laws(path: &str) -> Vec<&'static str> {
    if path.starts_with("plant") || path.starts_with("disturbance") {
        vec!["lqr", "dlqr", "fl", "lqi"]
    } else {
        vec![law_for(path)]
    }
}

fn example_text() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/example.toml");
    std::fs::read_to_string(path).unwrap()
}

/// The example with its commented-out keys (`# key = value`) written in, in their tables.
fn with_commented_keys(text: &str) -> String {
    let mut out = String::new();
    for line in text.lines() {
        if let Some(body) = line.strip_prefix('#')
            && let Some((key, value)) = body.trim().split_once('=')
            && !key.trim().is_empty()
            && key
                .trim()
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b == b'_')
            && toml::from_str::<Table>(&format!("{key} = {value}")).is_ok()
        {
            out.push_str(&format!("{} = {}\n", key.trim(), value.trim()));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// Dotted paths of every table and every leaf key, in document order of the sorted map.
fn walk(table: &Table, prefix: &str, tables: &mut Vec<String>, leaves: &mut Vec<(String, Value)>) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Value::Table(t) => {
                tables.push(path.clone());
                walk(t, &path, tables, leaves);
            }
            other => leaves.push((path, other.clone())),
        }
    }
}

fn table_at<'a>(root: &'a mut Table, path: &str) -> &'a mut Table {
    path.split('.')
        .filter(|s| !s.is_empty())
        .fold(root, |t, seg| match t.get_mut(seg) {
            Some(Value::Table(sub)) => sub,
            _ => panic!("no table {path}"),
        })
}

/// `root` with `path` set to `value`.
fn with(root: &Table, path: &str, value: Value) -> Table {
    let mut t = root.clone();
    let (parent, key) = path.rsplit_once('.').unwrap_or(("", path));
    table_at(&mut t, parent).insert(key.to_owned(), value);
    t
}

fn arr(items: Vec<Value>) -> Value {
    Value::Array(items)
}

fn table_of(key: &str, v: Value) -> Value {
    let mut t = Table::new();
    t.insert(key.into(), v);
    Value::Table(t)
}

fn date() -> Value {
    Value::Datetime("1979-05-27".parse().unwrap())
}

/// Values of the wrong type for a key that holds `v`.
fn wrong_types(v: &Value) -> Vec<(&'static str, Value)> {
    match v {
        Value::Float(_) | Value::Integer(_) => vec![
            ("a string", Value::String("abc".into())),
            ("a numeric string", Value::String("1.0".into())),
            ("a boolean", Value::Boolean(true)),
            ("a date", date()),
            ("an array", arr(vec![Value::Float(1.0)])),
            ("a table", table_of("x", Value::Float(1.0))),
        ],
        Value::Boolean(_) => vec![
            ("a number", Value::Integer(1)),
            ("a string", Value::String("true".into())),
            ("a float", Value::Float(0.0)),
            ("an array", arr(vec![Value::Boolean(true)])),
            ("a table", table_of("x", Value::Boolean(true))),
        ],
        Value::String(s) => vec![
            ("a number", Value::Integer(1)),
            ("a float", Value::Float(1.5)),
            ("a boolean", Value::Boolean(true)),
            ("a date", date()),
            ("an array", arr(vec![Value::String(s.clone())])),
            ("a table", table_of("x", Value::String(s.clone()))),
        ],
        Value::Array(items) => {
            let n = items.len();
            let mut short = items.clone();
            short.pop();
            let mut long = items.clone();
            long.push(items[0].clone());
            let mut with_string = items.clone();
            with_string[n - 1] = Value::String("abc".into());
            let mut with_bool = items.clone();
            with_bool[0] = Value::Boolean(false);
            let mut nested = items.clone();
            nested[0] = arr(vec![items[0].clone()]);
            vec![
                ("a string", Value::String("abc".into())),
                ("a number", items[0].clone()),
                ("a table", table_of("x", items[0].clone())),
                ("an array one too short", arr(short)),
                ("an array one too long", arr(long)),
                ("an empty array", arr(vec![])),
                ("an array with a string", arr(with_string)),
                ("an array with a boolean", arr(with_bool)),
                ("an array with an array", arr(nested)),
            ]
        }
        other => panic!(
            "the example has a {} value: add its wrong types",
            other.type_str()
        ),
    }
}

/// Out-of-range values of a number of this domain.
fn out_of_range(a: Accepts) -> Vec<Value> {
    let not_finite = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    let floats = |v: &[f64]| v.iter().map(|x| Value::Float(*x)).collect::<Vec<_>>();
    match a {
        Accepts::Positive => floats(&[&not_finite[..], &[-1.0, 0.0, -0.0, -1e300]].concat()),
        Accepts::NonNegative => floats(&[&not_finite[..], &[-1.0, -1e-300, -1e300]].concat()),
        Accepts::Finite => floats(&not_finite),
        Accepts::OneOf(_) | Accepts::Bool => vec![],
        Accepts::Whole(max) => {
            let mut v = floats(&[&not_finite[..], &[0.5, 1.0, -1.0]].concat());
            v.extend([Value::Integer(-1), Value::Integer(i64::MIN)]);
            if max < i64::MAX {
                v.push(Value::Integer(max + 1));
            }
            v
        }
    }
}

/// Finite, in-domain values at the ends of a domain: the flight must fly or refuse them.
fn extremes(a: Accepts) -> Vec<Value> {
    match a {
        Accepts::Whole(max) => vec![Value::Integer(max), Value::Integer(0)],
        _ => EXTREMES.iter().map(|x| Value::Float(*x)).collect(),
    }
}

/// Finite, in-domain values at the ends of f64: the flight must fly or refuse them, not panic.
const EXTREMES: [f64; 4] = [1e300, f64::MAX, 1e-300, 5e-324];

/// How a value is written in TOML, for the failure message.
fn shown(v: &Value) -> String {
    let text = toml::to_string(&table_of("k", v.clone())).unwrap();
    text.trim_end()
        .strip_prefix("k = ")
        .unwrap_or(&text)
        .replace('\n', " ")
}

#[test]
fn every_config_key_with_a_wrong_type_an_out_of_range_value_or_an_unknown_name_is_refused() {
    let fx = Fixture::new();
    let text = example_text();
    let example: Table = toml::from_str(&text).unwrap();
    // The commented-out keys apply with `fl.design = "lqr"` and no `*_gains` (as the example
    // says): a second base, where they are set.
    let mut commented: Table = toml::from_str(&with_commented_keys(&text)).unwrap();
    let fl = table_at(&mut commented, "fl");
    fl.insert("design".into(), Value::String("lqr".into()));
    fl.remove("attitude_gains");
    fl.remove("position_gains");

    let mut n = 0;
    let mut cases = Vec::new();
    // `hil sim`; and `hil gains` too for an extreme value (its report computes more from the
    // design: the poles).
    let mut case = |kind: &'static str, what: String, doc: &Table, law: &str, expect: Expect| {
        n += 1;
        let file = fx.path(&format!("c{n}.toml"));
        std::fs::write(&file, toml::to_string(doc).unwrap()).unwrap();
        let sim = ["sim", "--config", &file, "--law", law];
        let sim = [&sim[..], &["--duration", "0.01", "--json"]].concat();
        let mut commands = vec![sim];
        if let Expect::FlownOrRefused(names) = &expect {
            let gains = vec!["gains", "--config", &file, "--law", law, "--json"];
            commands.push(gains);
            for args in &commands[1..] {
                cases.push(Case {
                    kind,
                    what: what.clone(),
                    args: args.iter().map(|s| s.to_string()).collect(),
                    expect: Expect::FlownOrRefused(names.clone()),
                    _domain: None,
                });
            }
        }
        cases.push(Case {
            kind,
            what,
            args: commands[0].iter().map(|s| s.to_string()).collect(),
            expect,
            _domain: None,
        });
    };
    for base in [&example, &commented] {
        for law in ["lqr", "dlqr", "fl", "lqi"] {
            case(
                "valid base (sanity)",
                "the example".into(),
                base,
                law,
                Expect::Accepted,
            );
        }
    }

    let (mut tables, mut leaves) = (Vec::new(), Vec::new());
    walk(&example, "", &mut tables, &mut leaves);
    let (mut tables_b, mut leaves_b) = (Vec::new(), Vec::new());
    walk(&commented, "", &mut tables_b, &mut leaves_b);
    let known: BTreeSet<String> = leaves.iter().map(|(p, _)| p.clone()).collect();
    let commented_only: Vec<(String, Value)> = leaves_b
        .into_iter()
        .filter(|(p, _)| !known.contains(p))
        .collect();
    assert!(
        !commented_only.is_empty(),
        "the example's commented-out keys were not found"
    );
    let mut missing_domain = Vec::new();
    let all_leaves = leaves
        .iter()
        .map(|l| (l, &example))
        .chain(commented_only.iter().map(|l| (l, &commented)));
    let mut key_count = 0;
    for ((path, value), base) in all_leaves {
        key_count += 1;
        let Some(domain) = accepts(path) else {
            missing_domain.push(path.clone());
            continue;
        };
        let law = law_for(path);
        let refused =
            |names: &[&str]| Expect::Refused(names.iter().map(|s| s.to_string()).collect());
        // (a) a wrong type.
        for (desc, v) in wrong_types(value) {
            let what = format!("{path} = {} ({desc})", shown(&v));
            case(
                "config: wrong type",
                what,
                &with(base, path, v),
                law,
                refused(&[path]),
            );
        }
        // (b) out of range, and extreme but in range.
        let (table, key) = path.rsplit_once('.').unwrap();
        match (value, domain) {
            (Value::Array(items), _) => {
                for i in 0..items.len() {
                    for bad in out_of_range(domain) {
                        let mut v = items.clone();
                        v[i] = bad;
                        let v = arr(v);
                        let what = format!("{path} = {}", shown(&v));
                        let name = format!("{path}[{i}]");
                        let doc = with(base, path, v);
                        case("config: out of range", what, &doc, law, refused(&[&name]));
                    }
                }
                for x in extremes(domain) {
                    let mut v = items.clone();
                    v[0] = x;
                    let v = arr(v);
                    let what = format!("{path} = {}", shown(&v));
                    let doc = with(base, path, v);
                    for law in extreme_laws(path) {
                        // The key, or its element (`disturbance.noise[0]`).
                        case(
                            "config: extreme (robustness)",
                            what.clone(),
                            &doc,
                            law,
                            Expect::FlownOrRefused(vec![format!("`{path}")]),
                        );
                    }
                }
            }
            // Every value of the right type is in range.
            (Value::Boolean(_), Accepts::Bool) => {}
            (Value::String(_), Accepts::OneOf(allowed)) => {
                for bad in ["pid", "", "TABLE", " table", "lqr "] {
                    assert!(!allowed.contains(&bad));
                    let v = Value::String(bad.into());
                    let what = format!("{path} = {}", shown(&v));
                    let doc = with(base, path, v);
                    case("config: out of range", what, &doc, law, refused(&[path]));
                }
            }
            (_, _) => {
                for v in out_of_range(domain) {
                    let what = format!("{path} = {}", shown(&v));
                    let doc = with(base, path, v);
                    case("config: out of range", what, &doc, law, refused(&[path]));
                }
                for v in extremes(domain) {
                    let what = format!("{path} = {}", shown(&v));
                    let doc = with(base, path, v);
                    for law in extreme_laws(path) {
                        case(
                            "config: extreme (robustness)",
                            what.clone(),
                            &doc,
                            law,
                            Expect::FlownOrRefused(vec![format!("`{path}`")]),
                        );
                    }
                }
            }
        }
        // (c) the key misspelt (TOML keys are case-sensitive): an unknown sibling.
        let upper = format!("{table}.{}", key.to_uppercase());
        let doc = with(base, &upper, value.clone());
        case(
            "config: unknown key",
            upper.clone(),
            &doc,
            law,
            refused(&[&upper]),
        );
    }
    assert!(
        missing_domain.is_empty(),
        "keys of configs/example.toml with no line in `accepts`: {missing_domain:?}"
    );
    // (c) an unknown key in every table, and an unknown table in every table and at the top.
    for table in &tables {
        let law = law_for(table);
        let bogus = format!("{table}.bogus_key");
        let doc = with(&example, &bogus, Value::Float(1.0));
        let names = vec![bogus.clone()];
        case(
            "config: unknown key",
            bogus,
            &doc,
            law,
            Expect::Refused(names),
        );
        let sub = format!("{table}.bogus_table");
        let doc = with(&example, &sub, table_of("x", Value::Float(1.0)));
        let names = vec![sub.clone()];
        case(
            "config: unknown table",
            format!("[{sub}]"),
            &doc,
            law,
            Expect::Refused(names),
        );
        // (a) a table given as a scalar or an array.
        for (desc, v) in [
            ("a number", Value::Integer(1)),
            ("a string", Value::String("abc".into())),
            ("an array", arr(vec![Value::Integer(1)])),
        ] {
            let what = format!("{table} = {} ({desc})", shown(&v));
            let doc = with(&example, table, v);
            let names = vec![table.clone()];
            case(
                "config: wrong type",
                what,
                &doc,
                law,
                Expect::Refused(names),
            );
        }
    }
    for (what, doc) in [
        (
            "[bogus_table] x = 1",
            with(&example, "bogus_table", table_of("x", Value::Float(1.0))),
        ),
        (
            "[bogus_table] (empty)",
            with(&example, "bogus_table", Value::Table(Table::new())),
        ),
        (
            "bogus_key = 1 (top level)",
            with(&example, "bogus_key", Value::Float(1.0)),
        ),
    ] {
        let name = what
            .trim_start_matches('[')
            .split([']', ' '])
            .next()
            .unwrap();
        let names = vec![name.to_owned()];
        case(
            "config: unknown table",
            what.into(),
            &doc,
            "lqr",
            Expect::Refused(names),
        );
    }
    println!(
        "configs/example.toml: {key_count} keys ({} commented out), {} tables",
        commented_only.len(),
        tables.len()
    );
    run_all("config keys", fx.dir.path(), cases);
}

// ---------------------------------------------------------------------------------------------
// 2. Every option of every subcommand.

/// Subcommands left out, and why. Every other subcommand of `hil --help` must have a line in
/// [`base_args`].
const EXEMPT_SUBCOMMANDS: [(&str, &str); 1] = [("help", "clap's own: prints help")];

/// The subcommands in `hil --help`, a group's as `group sub` (`fmu export`).
fn subcommands() -> Vec<String> {
    let listed = |args: &[&str]| -> Option<Vec<String>> {
        let o = Command::new(HIL).args(args).arg("--help").output().unwrap();
        assert!(o.status.success(), "hil {args:?} --help");
        let text = String::from_utf8(o.stdout).unwrap();
        let list = text.split("Commands:").nth(1)?;
        Some(
            list.lines()
                .skip(1)
                .take_while(|l| l.starts_with("  "))
                .filter_map(|l| l.split_whitespace().next())
                .map(String::from)
                .collect(),
        )
    };
    let mut subs = Vec::new();
    for top in listed(&[]).expect("hil --help lists its commands") {
        let inner = if top == "help" { None } else { listed(&[&top]) };
        match inner {
            Some(inner) => subs.extend(
                inner
                    .into_iter()
                    .filter(|s| s != "help")
                    .map(|s| format!("{top} {s}")),
            ),
            None => subs.push(top),
        }
    }
    subs
}

/// What an option takes: the test gives it everything else.
#[derive(Debug, Clone, Copy)]
enum Kind {
    /// A positive, finite number of seconds.
    Seconds,
    /// A positive, finite rate in Hz.
    Rate,
    /// A whole number >= 1.
    Count,
    /// A SCHED_FIFO priority, 1 to 99.
    RtPriority,
    /// A whole number of µs >= 0.
    Micros,
    /// A CPU number (one the machine does not have is accepted and reported: none of the
    /// real-time settings is fatal when refused, by design).
    Cpu,
    /// A UDP port with room for the next one.
    Port,
    /// A MAVLink system id, 1 to 255 (0 is broadcast).
    SysId,
    /// One of a clap value enum.
    Enum,
    /// A comma-separated list of names, of which this is one.
    List(&'static str),
    /// Two CPU numbers, `A,B`.
    CpuPair,
    /// `LAT,LON,ALT`.
    Origin,
    /// A socket address `IP:PORT`.
    SocketAddr,
    /// A humantime duration (`100ms`) > 0.
    HumanDuration,
    /// A link URL.
    Link,
    /// A Zenoh endpoint `tcp/HOST:PORT` or `udp/HOST:PORT`.
    ZenohEndpoint,
    /// A file we read.
    InputFile,
    /// `NAME=VALUE`, the value a finite number.
    Param,
    /// `paper`, `paper-step` or a waypoint file.
    Reference,
    /// `hover:ALT` or a stick script.
    Pilot,
    /// A file we write: its folder must exist, and it must not be a folder.
    OutputFile,
    /// A folder we write into (created if missing): it must not be a file.
    OutputDir,
    /// A folder that must exist.
    ExistingDir,
    /// The iceoryx2 root: an absolute path, not a file.
    Iox2Root,
    /// `--run-id`: 1 to 64 characters of A-Z a-z 0-9 _ -.
    RunId,
    /// `--iox2-prefix`: 1 to 32 characters of A-Z a-z 0-9 _ -.
    Prefix,
    /// A command line whose program must exist and be executable.
    CommandLine,
    /// A length in metres > 0.
    Metres,
    /// `hil sweep --vary KEY=V1,V2,…|KEY=A:B:N`.
    Vary,
    /// `hil sweep --margin KEY[=LO:HI]`.
    Margin,
    /// Exempt: every value is a valid value (the reason is given).
    Exempt(&'static str),
}

/// Every value-taking option, by its name and its value placeholder in `--help`. An option
/// that is not here fails the test.
fn kind_of(name: &str, placeholder: &str) -> Option<Kind> {
    use Kind::*;
    Some(match (name, placeholder) {
        ("--duration" | "--peer-timeout" | "--cmd-timeout" | "--state-timeout", "S") => Seconds,
        ("--plant-rate" | "--control-rate" | "--rate", "HZ") => Rate,
        ("--decimate", "N") => Count,
        ("--rt-priority", "N" | "auto|off|N") => RtPriority,
        ("--cpu-dma-latency", "US") => Micros,
        ("--cpu", "N") => Cpu,
        ("--udp-port", "PORT") => Port,
        ("--peer-sysid", "N") => SysId,
        ("--law", "LAW")
        | ("--sync", "SYNC")
        | ("--wait", "WAIT")
        | ("--transport", "TRANSPORT")
        | ("--failsafe", "FAILSAFE")
        | ("--protocol", "PROTOCOL") => Enum,
        ("--laws", "LAWS") => List("lqr"),
        ("--syncs", "SYNCS") => List("free"),
        ("--waits", "WAITS") => List("sleep"),
        ("--baselines", "BASELINES") => List("udp"),
        ("--cpus", "P,C") | ("--bridge-cpus", "B,V") => CpuPair,
        ("--origin", "LAT,LON,ALT") => Origin,
        ("--bind", "ADDR") | ("--foxglove", "[ADDR]") => SocketAddr,
        ("--foxglove-rate", "HZ") => Rate,
        ("--mcap", "FILE.mcap") => OutputFile,
        ("--cmd-timeout" | "--state-timeout", "DURATION") => HumanDuration,
        ("--link", "URL") => Link,
        ("--zenoh-listen" | "--zenoh-connect", "ENDPOINT") => ZenohEndpoint,
        ("--config", "FILE.toml") | ("--fmu", "MODEL.fmu") | ("--library", "FILE.so") => InputFile,
        ("--out", "FILE.fmu") => OutputFile,
        ("--fmi-interface", "FMI_INTERFACE")
        | ("--fmi-version", "FMI_VERSION")
        | ("--controller", "CONTROLLER") => Enum,
        ("--param", "NAME=VALUE") => Param,
        ("--inputs" | "--outputs", "NAME,...") => {
            Exempt("the FMU's variables by name: checked against the FMU (tests/fmu.rs)")
        }
        ("--model-outputs" | "--model-inputs", "NAME,...") => Exempt(
            "a model's signal names, used with --fmu: checked against the controller FMU (tests/fmu.rs)",
        ),
        ("--controller-fmu", "CONTROLLER.fmu") => {
            Exempt("needs --fmu: checked with two FMUs (tests/fmu.rs)")
        }
        ("--fmu-preload", "LIB.so") | ("--input-csv", "FILE.csv") => {
            Exempt("needs --fmu: checked with an FMU (tests/fmu.rs)")
        }
        ("--reference", "paper|paper-step|FILE.csv") => Reference,
        ("--pilot", "FILE.csv|hover:ALT") => Pilot,
        ("--events", "FILE.jsonl") => OutputFile,
        ("--out", "FILE.csv" | "FILE.png") | ("--plot", "FILE.png") | ("--json", "FILE") => {
            OutputFile
        }
        ("--hgrm", "DIR") => OutputDir,
        ("--uds-dir", "DIR") => ExistingDir,
        ("--iox2-root", "DIR") => Iox2Root,
        ("--run-id", "RUN_ID") => RunId,
        ("--iox2-prefix", "PREFIX") => Prefix,
        ("--title", "TITLE") => Exempt("any text is a title"),
        ("--kill-every", "S") => Seconds,
        ("--kills", "N") => Count,
        ("--victims", "VICTIMS") => List("controller"),
        ("--rig", "RIG") => Enum,
        ("--seed", "SEED") => Exempt("every u64 is a seed (clap refuses the rest)"),
        ("--out-dir", "DIR") => OutputDir,
        ("--port", "PORT") => Port,
        ("--controller-cmd", "CMD") => CommandLine,
        ("--jobs", "N") => Count,
        ("--tolerance", "M") => Metres,
        ("--vary", "KEY=VALUES") => Vary,
        ("--margin", "KEY[=LO:HI]") => Margin,
        _ => return None,
    })
}

/// Flags that take no value and print instead of running: not bad input in any form.
const INFO_FLAGS: [&str; 2] = ["--help", "--version"];

/// Bad values of an option of this kind: (tally kind, value, what else the message must name:
/// the path, for a path).
fn bad_values(kind: Kind, fx: &Fixture) -> Vec<(&'static str, String, Option<String>)> {
    let v = |label: &'static str, values: &[&str]| -> Vec<(&'static str, String, Option<String>)> {
        values
            .iter()
            .map(|s| (label, s.to_string(), None))
            .collect()
    };
    let p = |label: &'static str, path: String| (label, path.clone(), Some(path));
    let not_a_number = ["abc", "", "1s", "0x10", "1,5"];
    match kind {
        Kind::Seconds | Kind::Rate => [
            v("option: wrong type", &not_a_number),
            v(
                "option: out of range",
                &[
                    "-1", "0", "-0", "nan", "NaN", "inf", "-inf", "1e300", "-1e300",
                ],
            ),
        ]
        .concat(),
        Kind::Count | Kind::Micros | Kind::Cpu => [
            v(
                "option: wrong type",
                &[&not_a_number[..], &["1.5", "nan"]].concat(),
            ),
            v("option: out of range", &["-1", "99999999999999999999999"]),
            if matches!(kind, Kind::Count) {
                v("option: out of range", &["0"])
            } else {
                vec![]
            },
        ]
        .concat(),
        Kind::RtPriority => [
            v(
                "option: wrong type",
                &[&not_a_number[..], &["1.5", "Auto", "on", "autox"]].concat(),
            ),
            v("option: out of range", &["0", "100", "-1", "99999999999"]),
        ]
        .concat(),
        Kind::Port => [
            v(
                "option: wrong type",
                &[&not_a_number[..], &["1.5"]].concat(),
            ),
            v(
                "option: out of range",
                &["0", "-1", "65535", "65536", "99999999999"],
            ),
        ]
        .concat(),
        Kind::SysId => [
            v(
                "option: wrong type",
                &[&not_a_number[..], &["1.5"]].concat(),
            ),
            v("option: out of range", &["0", "-1", "256"]),
        ]
        .concat(),
        Kind::Enum => v(
            "option: wrong type",
            &["abc", "", "1", "1.5", "LQR,FREE", "Lqr"],
        ),
        Kind::List(valid) => [
            v("option: wrong type", &["abc", "", "1", "1.5"]),
            vec![
                ("option: wrong type", format!("{valid},abc"), None),
                ("option: wrong type", format!("{valid},"), None),
                ("option: wrong type", format!(",{valid}"), None),
                ("option: wrong type", valid.to_uppercase(), None),
            ],
        ]
        .concat(),
        Kind::CpuPair => [
            v(
                "option: wrong type",
                &["abc", "", "1", "1,", ",1", "0,1,2", "1.5,0", "0;1"],
            ),
            v(
                "option: out of range",
                &["-1,0", "0,-1", "99999999999999999999999,0"],
            ),
        ]
        .concat(),
        Kind::Origin => [
            v(
                "option: wrong type",
                &["abc", "", "1", "1,2", "1,2,3,4", "a,b,c", "1;2;3"],
            ),
            v(
                "option: out of range",
                &[
                    "91,0,0", "-91,0,0", "0,181,0", "0,-181,0", "nan,0,0", "0,inf,0", "0,0,nan",
                ],
            ),
            v("option: out of range", &["0,0,-inf", "0,0,1e400"]),
        ]
        .concat(),
        Kind::SocketAddr => v(
            "option: wrong type",
            &[
                "abc",
                "",
                "1",
                "127.0.0.1",
                "127.0.0.1:99999",
                "localhost:14560",
                "::1:5",
            ],
        ),
        Kind::HumanDuration => [
            v(
                "option: wrong type",
                &["abc", "", "5", "1.5", "ms", "1 parsec"],
            ),
            v(
                "option: out of range",
                &[
                    "0s",
                    "0ms",
                    "-1s",
                    "nan",
                    "inf",
                    "100000000years",
                    "99999999999999999999s",
                ],
            ),
        ]
        .concat(),
        Kind::Link => [
            v(
                "option: wrong type",
                &[
                    "abc",
                    "",
                    "1",
                    "udp://",
                    "udp://127.0.0.1",
                    "udp-listen://:14560",
                    "tcp://127.0.0.1:5760",
                    "udp://127.0.0.1:99999",
                    "serial:///dev/null?baud=fast",
                    "serial:///dev/null?baud=0",
                    "serial:///dev/null?parity=even",
                ],
            ),
            vec![(
                "option: no such path",
                format!("serial://{}", fx.missing("tty")),
                Some(fx.missing("tty")),
            )],
        ]
        .concat(),
        Kind::ZenohEndpoint => v(
            "option: wrong type",
            &[
                "abc",
                "",
                "tcp",
                "tcp/",
                "quic/127.0.0.1:7447",
                "tcp://127.0.0.1:7447",
                "tcp/127.0.0.1",
                "tcp/127.0.0.1:99999",
                "tcp/:7447",
                "tcp/[::1:7447",
                "udp/a b:7447",
            ],
        ),
        Kind::Param => v(
            "option: wrong type",
            &["l", "=1", "l=abc", "l=NaN", "l=", ""],
        ),
        Kind::InputFile => vec![
            p("option: no such path", fx.missing("c.toml")),
            p("option: no such path", fx.path("absent.toml")),
            p("option: a folder for a file", fx.folder()),
            ("option: wrong type", String::new(), None),
        ],
        Kind::Reference => [
            v(
                "option: wrong type",
                &["abc", "", "1", "PAPER", "paper,", "paper-steps"],
            ),
            vec![
                p("option: no such path", fx.missing("ref.csv")),
                p("option: a folder for a file", fx.folder()),
            ],
        ]
        .concat(),
        Kind::Pilot => [
            v(
                "option: out of range",
                &[
                    "hover:",
                    "hover:x",
                    "hover:0",
                    "hover:-1",
                    "hover:nan",
                    "hover:inf",
                    "hover:1e9",
                    "hover:100.5",
                ],
            ),
            vec![
                p("option: no such path", fx.missing("sticks.csv")),
                p("option: a folder for a file", fx.folder()),
                p("option: wrong type", fx.file()),
                ("option: wrong type", String::new(), None),
            ],
        ]
        .concat(),
        Kind::OutputFile => vec![
            p("option: no such path", fx.missing("out.x")),
            p("option: a folder for a file", fx.folder()),
            ("option: wrong type", String::new(), None),
        ],
        Kind::OutputDir => vec![
            p("option: a file for a folder", fx.file()),
            ("option: wrong type", String::new(), None),
        ],
        Kind::ExistingDir => vec![
            p("option: no such path", fx.missing("d")),
            p("option: a file for a folder", fx.file()),
            ("option: wrong type", String::new(), None),
        ],
        Kind::Iox2Root => vec![
            ("option: wrong type", "relative/dir/".into(), None),
            ("option: wrong type", String::new(), None),
            p("option: a file for a folder", fx.file()),
        ],
        Kind::RunId => [
            v(
                "option: wrong type",
                &["a/b", "", "a b", "ü", "../x", "a.b"],
            ),
            vec![("option: out of range", "x".repeat(65), None)],
        ]
        .concat(),
        Kind::Prefix => [
            v("option: wrong type", &["a/b", "", "a b", "ü", "."]),
            vec![("option: out of range", "x".repeat(33), None)],
        ]
        .concat(),
        Kind::CommandLine => [
            v(
                "option: wrong type",
                &[
                    "",
                    "   ",
                    "'unclosed",
                    "trailing\\",
                    "no-such-program-hil-xyz",
                ],
            ),
            vec![
                p("option: no such path", fx.missing("controller")),
                p("option: not a program", fx.file()),
                p("option: not a program", fx.folder()),
            ],
        ]
        .concat(),
        Kind::Metres => [
            v("option: wrong type", &not_a_number),
            v(
                "option: out of range",
                &["-1", "0", "-0", "nan", "inf", "-inf", "-1e300"],
            ),
        ]
        .concat(),
        Kind::Vary => [
            v(
                "option: wrong type",
                &[
                    "abc",
                    "",
                    "=1",
                    "disturbance.mass_scale",
                    "disturbance.mass_scale=",
                    "disturbance.mass_scale=1,,2",
                    "disturbance.mass_scale=abc",
                    "disturbance.mass_scale=1:2",
                    "disturbance.mass_scale=1:2:x",
                    "disturbance.force[x]=1",
                    "plant.bogus_key=1",
                    "bogus.m=1",
                    "plant.m.x=1",
                ],
            ),
            v(
                "option: out of range",
                &[
                    "disturbance.mass_scale=1,-1",
                    "disturbance.mass_scale=0:1:2",
                    "disturbance.mass_scale=1:2:0",
                    "disturbance.mass_scale=1:2:99999999",
                    "disturbance.mass_scale=nan",
                    "disturbance.force[3]=1",
                    "disturbance.delay_steps=1.5",
                    "disturbance.delay_steps=100001",
                    "disturbance.noise=1000",
                ],
            ),
        ]
        .concat(),
        Kind::Margin => [
            v(
                "option: wrong type",
                &[
                    "abc",
                    "",
                    "plant.bogus_key",
                    "disturbance.mass_scale=",
                    "disturbance.mass_scale=1",
                    "disturbance.mass_scale=a:b",
                    "fl.design",
                    "plant.omega_max",
                ],
            ),
            v(
                "option: out of range",
                &["disturbance.mass_scale=2:1", "disturbance.mass_scale=nan:1"],
            ),
        ]
        .concat(),
        Kind::Exempt(_) => vec![],
    }
}

/// (name, value placeholder) of every option in `hil SUB --help`.
fn options_of(sub: &str) -> Vec<(String, Option<String>)> {
    let o = Command::new(HIL)
        .args(sub.split_whitespace())
        .arg("--help")
        .output()
        .unwrap();
    assert!(o.status.success(), "hil {sub} --help");
    let text = String::from_utf8(o.stdout).unwrap();
    let mut out = Vec::new();
    for line in text.lines() {
        let mut words = line.split_whitespace().peekable();
        if words
            .peek()
            .is_some_and(|w| w.len() == 3 && w.starts_with('-') && w.ends_with(','))
        {
            words.next();
        }
        let Some(name) = words.next().filter(|w| w.starts_with("--") && w.len() > 2) else {
            continue;
        };
        // `<V>`: a value; `[<V>]`: an optional value, kept as `[V]`.
        let placeholder = words.next().and_then(|w| {
            if let Some(v) = w.strip_prefix("[<").and_then(|w| w.strip_suffix(">]")) {
                Some(format!("[{v}]"))
            } else {
                w.strip_prefix('<')
                    .and_then(|w| w.strip_suffix('>'))
                    .map(String::from)
            }
        });
        out.push((name.to_owned(), placeholder));
    }
    assert!(out.iter().any(|(n, _)| n == "--help"), "{sub}: {text}");
    out
}

/// A subcommand's positional arguments, and its (option, value) pairs (`""`: a flag).
type Base = (Vec<String>, Vec<(&'static str, String)>);

/// Valid arguments that make a subcommand short: a flight of 10 ms, a peer given up on after
/// 0.2 s, one small bench case. Each is (option, value) so that the option under test can take
/// its place; the positional arguments go first.
fn base_args(sub: &str, fx: &Fixture) -> Option<Base> {
    let s = |x: &str| x.to_owned();
    let flight = || vec![("--duration", s("0.01")), ("--json", String::new())];
    let peer = || {
        let mut v = flight();
        v.push(("--peer-timeout", s("0.2")));
        v
    };
    Some(match sub {
        "sim" => (vec![], flight()),
        "gains" => (vec![], vec![("--json", String::new())]),
        "plot" => (
            vec![fx.path("log.csv")],
            vec![("--out", fx.path("plot.png"))],
        ),
        // Two children that start in a debug build: more time to meet.
        "run" => (vec![], {
            let mut v = flight();
            v.extend([("--peer-timeout", s("10")), ("--sync", s("lockstep"))]);
            v
        }),
        "plant" | "controller" => (vec![], peer()),
        "sweep" => (
            vec![],
            vec![("--laws", s("lqr")), ("--duration", s("0.01"))],
        ),
        "clean" => (vec![], vec![("--json", String::new())]),
        "fmu export" => (
            vec![],
            vec![("--out", fx.path("q.fmu")), ("--library", fx.file())],
        ),
        "contract" => (vec![], vec![("--json", String::new())]),
        "bridge" => (vec![], {
            let mut v = peer();
            v.push(("--link", s("udp://127.0.0.1:9")));
            v
        }),
        "vehicle" => (vec![], {
            let mut v = peer();
            v.push(("--link", s("udp-listen://127.0.0.1:0")));
            v
        }),
        "bench" => (
            vec![],
            vec![
                ("--laws", s("lqr")),
                ("--syncs", s("free")),
                ("--waits", s("sleep")),
                ("--baselines", s("none")),
                ("--duration", s("0.05")),
            ],
        ),
        // One kill of a real rig: the shortest soak there is.
        "soak" => (
            vec![],
            vec![
                ("--kills", s("1")),
                ("--kill-every", s("0.5")),
                ("--duration", s("1")),
                ("--json", String::new()),
            ],
        ),
        _ => return None,
    })
}

/// `hil SUB` with the base arguments less `testing`, a fresh iceoryx2 domain where the
/// subcommand has one, then `extra`.
fn invocation(
    sub: &str,
    fx: &Fixture,
    options: &[(String, Option<String>)],
    testing: Option<&str>,
    extra: &[String],
) -> (Vec<String>, Option<Domain>) {
    let (positional, base) = base_args(sub, fx).expect("a subcommand with base arguments");
    let has = |n: &str| options.iter().any(|(o, _)| o == n);
    let mut args: Vec<String> = sub.split_whitespace().map(String::from).collect();
    args.extend(positional);
    for (name, value) in base {
        if Some(name) == testing {
            continue;
        }
        args.push(name.to_owned());
        if !value.is_empty() {
            args.push(value);
        }
    }
    let domain = has("--iox2-prefix").then(Domain::new);
    if let Some(d) = &domain {
        for pair in d.args().chunks(2) {
            if has(&pair[0]) && Some(pair[0].as_str()) != testing {
                args.extend(pair.iter().cloned());
            }
        }
    }
    args.extend(extra.iter().cloned());
    (args, domain)
}

#[test]
fn every_option_of_every_subcommand_with_a_wrong_type_an_out_of_range_value_or_an_unknown_name_is_refused()
 {
    let fx = Fixture::new();
    // A run log for `hil plot`.
    let o = Command::new(HIL)
        .args(["sim", "--duration", "0.05", "--out", &fx.path("log.csv")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let mut cases = Vec::new();
    let mut untabled = Vec::new();
    let mut exempt = Vec::new();
    let mut option_count = 0;
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut tested = Vec::new();
    // Every option of any subcommand: one that a subcommand does not list is refused by it (the
    // bridge has no `--transport`, the vehicle no `--iox2-prefix`), not taken and ignored.
    let every_option: BTreeMap<String, Option<String>> = subcommands()
        .iter()
        .filter(|s| !EXEMPT_SUBCOMMANDS.iter().any(|(e, _)| e == s))
        .flat_map(|s| options_of(s))
        .collect();
    for sub in subcommands() {
        let sub = sub.as_str();
        if let Some((_, why)) = EXEMPT_SUBCOMMANDS.iter().find(|(s, _)| *s == sub) {
            exempt.push(format!("hil {sub}: {why}"));
            continue;
        }
        if base_args(sub, &fx).is_none() {
            untabled.push(format!("hil {sub}: no line in `base_args`"));
            continue;
        }
        tested.push(sub.to_owned());
        let options = options_of(sub);
        let (args, domain) = invocation(sub, &fx, &options, None, &[]);
        // The base itself is valid: what follows is refused for the one bad value alone.
        let expect = match sub {
            "sim" | "gains" | "plot" | "run" | "clean" | "contract" | "sweep" => Expect::Accepted,
            _ => Expect::NotRefused,
        };
        if sub != "bench" {
            cases.push(Case {
                kind: "valid base (sanity)",
                what: "the base arguments".into(),
                args,
                expect,
                _domain: domain,
            });
        }
        // An unknown option, an unknown short option and a stray positional argument.
        for (what, extra) in [
            ("--bogus-option", vec!["--bogus-option"]),
            ("--bogus-option", vec!["--bogus-option", "1"]),
            ("--bogus-option", vec!["--bogus-option=1"]),
            ("-Z", vec!["-Z"]),
            ("stray", vec!["stray"]),
        ] {
            let extra = names(&extra);
            let (args, domain) = invocation(sub, &fx, &options, None, &extra);
            cases.push(Case {
                kind: "option: unknown name",
                what: extra.join(" "),
                args,
                expect: Expect::Refused(vec![what.to_owned()]),
                _domain: domain,
            });
        }
        for (name, placeholder) in &every_option {
            if options.iter().any(|(n, _)| n == name) {
                continue;
            }
            let mut extra = vec![name.clone()];
            if placeholder.is_some() {
                extra.push("1".into());
            }
            let (args, domain) = invocation(sub, &fx, &options, None, &extra);
            cases.push(Case {
                kind: "option: another subcommand's",
                what: extra.join(" "),
                args,
                expect: Expect::Refused(vec![name.clone()]),
                _domain: domain,
            });
        }
        for (name, placeholder) in &options {
            option_count += 1;
            let Some(placeholder) = placeholder else {
                if INFO_FLAGS.contains(&name.as_str()) {
                    continue;
                }
                // A flag given a value.
                let extra = vec![format!("{name}=abc")];
                let (args, domain) = invocation(sub, &fx, &options, Some(name), &extra);
                cases.push(Case {
                    kind: "option: a value to a flag",
                    what: extra[0].clone(),
                    args,
                    expect: Expect::Refused(vec![name.clone()]),
                    _domain: domain,
                });
                continue;
            };
            let Some(kind) = kind_of(name, placeholder) else {
                untabled.push(format!("hil {sub} {name} <{placeholder}>"));
                continue;
            };
            // The value left out (an optional value may be).
            if !placeholder.starts_with('[') {
                let (args, domain) =
                    invocation(sub, &fx, &options, Some(name), std::slice::from_ref(name));
                cases.push(Case {
                    kind: "option: missing value",
                    what: name.clone(),
                    args,
                    expect: Expect::Refused(vec![name.clone()]),
                    _domain: domain,
                });
            }
            if let Kind::Exempt(why) = kind {
                exempt.push(format!("hil {sub} {name}: {why}"));
            }
            for (label, value, also) in bad_values(kind, &fx) {
                let expected: Vec<String> =
                    [Some(name.clone()), also].into_iter().flatten().collect();
                // `--opt VALUE`; and `--opt=VALUE` too where a value that starts with `-` could
                // be taken for an option.
                let mut forms = vec![vec![name.clone(), value.clone()]];
                if value.starts_with('-') {
                    forms.push(vec![format!("{name}={value}")]);
                }
                for extra in forms {
                    let (args, domain) = invocation(sub, &fx, &options, Some(name), &extra);
                    cases.push(Case {
                        kind: label,
                        what: format!("{sub} {}", shell_words(&extra)),
                        args,
                        expect: Expect::Refused(expected.clone()),
                        _domain: domain,
                    });
                }
            }
        }
    }
    // The positional run log of `hil plot`.
    for (label, path) in [
        ("option: no such path", fx.missing("run.csv")),
        ("option: a folder for a file", fx.folder()),
        ("option: wrong type", fx.file()),
    ] {
        let args = names(&["plot", &path, "--out", &fx.path("p.png")]);
        cases.push(Case {
            kind: label,
            what: format!("plot {path}"),
            args,
            expect: Expect::Refused(vec![path.clone()]),
            _domain: None,
        });
    }
    // An unknown subcommand.
    cases.push(Case {
        kind: "option: unknown name",
        what: "hil bogus-command".into(),
        args: names(&["bogus-command"]),
        expect: Expect::Refused(names(&["bogus-command"])),
        _domain: None,
    });
    assert!(
        untabled.is_empty(),
        "subcommands and options with no line in `base_args` or `kind_of`: {untabled:#?}"
    );
    println!(
        "{option_count} options of {} subcommands ({}); exempt from bad values:",
        tested.len(),
        tested.join(", ")
    );
    for e in &exempt {
        println!("  {e}");
    }
    run_all("options", fx.dir.path(), cases);
    // Every invocation had a domain of its own, folder included (`hil bench` too): none left
    // anything in iceoryx2's default folder, a refused or killed one neither.
    let stray = in_default_folder(&test_prefixes());
    assert!(stray.is_empty(), "left in the default folder: {stray:#?}");
    let stray = in_shm(&test_prefixes());
    assert!(stray.is_empty(), "left in /dev/shm: {stray:#?}");
}
