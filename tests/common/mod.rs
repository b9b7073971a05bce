//! Helpers shared by the tests that start the real `hil` binary.
#![allow(dead_code)]

use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;

pub const HIL: &str = env!("CARGO_BIN_EXE_hil");

/// One test's iceoryx2 domain: a unique prefix and its own folder.
pub struct Domain {
    prefix: String,
    root: tempfile::TempDir,
}

impl Domain {
    pub fn new() -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let prefix = format!(
            "hilt{}x{}_",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        Self {
            prefix,
            root: tempfile::tempdir().unwrap(),
        }
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn root_path(&self) -> &std::path::Path {
        self.root.path()
    }

    pub fn args(&self) -> Vec<String> {
        vec![
            "--iox2-prefix".into(),
            self.prefix.clone(),
            "--iox2-root".into(),
            format!("{}/", self.root.path().display()),
        ]
    }

    /// Files this domain left in /dev/shm and in its folder.
    pub fn leftovers(&self) -> Vec<String> {
        let mut left: Vec<String> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&self.prefix))
            .collect();
        let mut stack = vec![self.root.path().to_owned()];
        while let Some(dir) = stack.pop() {
            for e in std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()) {
                if e.file_type().unwrap().is_dir() {
                    stack.push(e.path());
                } else {
                    left.push(e.path().display().to_string());
                }
            }
        }
        left
    }

    /// `hil SUB ARGS` in this domain; `hil vehicle` speaks no iceoryx2 and refuses the
    /// domain's options, so it gets none.
    pub fn hil(&self, sub: &str, args: &[&str]) -> Command {
        let mut c = Command::new(HIL);
        c.arg(sub).args(args);
        if sub != "vehicle" {
            c.args(self.args());
        }
        c
    }

    pub fn spawn(&self, sub: &str, args: &[&str]) -> Child {
        self.hil(sub, args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }
}

/// The start of the prefix of every [`Domain`] of this test process.
pub fn test_prefixes() -> String {
    format!("hilt{}x", std::process::id())
}

/// Files in iceoryx2's default folder (/tmp/iceoryx2, sockets included) whose names start with
/// `prefix`: what a domain given no folder of its own left behind.
pub fn in_default_folder(prefix: &str) -> Vec<String> {
    files_under("/tmp/iceoryx2", prefix)
}

/// Shared-memory files (/dev/shm) whose names start with `prefix`.
pub fn in_shm(prefix: &str) -> Vec<String> {
    files_under("/dev/shm", prefix)
}

fn files_under(top: &str, prefix: &str) -> Vec<String> {
    let mut left = Vec::new();
    let mut stack = vec![std::path::PathBuf::from(top)];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(e.path());
            } else if e.file_name().to_string_lossy().starts_with(prefix) {
                left.push(e.path().display().to_string());
            }
        }
    }
    left
}

pub fn json_of(o: &Output, what: &str) -> Value {
    assert!(
        o.status.success(),
        "{what} failed ({}): {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{what}: {e}: {}", String::from_utf8_lossy(&o.stdout)))
}

/// Reads a child's stderr lines into a shared buffer, so a test can watch for a message.
pub fn watch(child: &mut Child) -> std::sync::Arc<std::sync::Mutex<String>> {
    use std::io::BufRead;
    let buf = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let err = child.stderr.take().unwrap();
    let b = std::sync::Arc::clone(&buf);
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let mut s = b.lock().unwrap();
            s.push_str(&line);
            s.push('\n');
        }
    });
    buf
}

pub fn wait_for_text(buf: &std::sync::Mutex<String>, needle: &str, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if buf.lock().unwrap().contains(needle) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

pub fn kill9(child: &mut Child) {
    unsafe {
        libc::kill(child.id() as i32, libc::SIGKILL);
    }
    let _ = child.wait();
}

/// The environment variable naming the Python the tests run their peers with; the README's test
/// command points it at the virtual environment it makes (`target/venv`).
pub const PYTHON_ENV: &str = "HIL_PYTHON";

/// A command of the tests' Python (`HIL_PYTHON`, else `python3`) that has every one of
/// `modules`: the test fails here, naming the missing module and how to get it, rather than
/// later with an import error, and never skips.
pub fn python_with(modules: &[&str]) -> Command {
    let python = std::env::var(PYTHON_ENV).unwrap_or_else(|_| "python3".into());
    for m in modules {
        let o = Command::new(&python)
            .args(["-c", &format!("import {m}")])
            .output()
            .unwrap_or_else(|e| panic!("cannot run the Python `{python}` ({PYTHON_ENV}): {e}"));
        assert!(
            o.status.success(),
            "the Python `{python}` has no module `{m}` (tests/requirements.txt): run the \
             README's test command, which installs it into target/venv and sets {PYTHON_ENV}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    Command::new(python)
}

/// A process's events output (`--events`), read the way the tools read it: by record, never
/// by searching the human log.
pub struct Events {
    path: std::path::PathBuf,
    _dir: tempfile::TempDir,
}

impl Events {
    pub fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        Self {
            path: dir.path().join("events.jsonl"),
            _dir: dir,
        }
    }

    /// `--events PATH`, to append to a process's arguments.
    pub fn args(&self) -> [String; 2] {
        ["--events".into(), self.path.display().to_string()]
    }

    pub fn records(&self) -> Vec<hil_record::events::EventRecord> {
        hil_record::events::read_records(&std::fs::read_to_string(&self.path).unwrap_or_default())
    }

    /// The records named `event` so far.
    pub fn named(&self, event: &str) -> Vec<hil_record::events::EventRecord> {
        self.records()
            .into_iter()
            .filter(|r| r.kind.name() == event)
            .collect()
    }

    pub fn count(&self, event: &str) -> usize {
        self.named(event).len()
    }

    /// Waits up to `limit` for at least `n` records named `event`.
    pub fn wait_for_n(&self, event: &str, n: usize, limit: Duration) -> bool {
        let start = Instant::now();
        while start.elapsed() < limit {
            if self.count(event) >= n {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }

    pub fn wait_for(&self, event: &str, limit: Duration) -> bool {
        self.wait_for_n(event, 1, limit)
    }

    /// Every record but the status ones, for a failure message.
    pub fn dump(&self) -> String {
        self.records()
            .iter()
            .filter(|r| r.kind.name() != "status")
            .map(|r| format!("{r:?}\n"))
            .collect()
    }
}

impl Domain {
    /// [`Domain::spawn`] with an events output of its own.
    pub fn spawn_with_events(&self, sub: &str, args: &[&str]) -> (Child, Events) {
        let ev = Events::new();
        let a = ev.args();
        let mut all: Vec<&str> = args.to_vec();
        all.extend(a.iter().map(String::as_str));
        (self.spawn(sub, &all), ev)
    }
}

/// The kernel's drop count of the UDP socket bound to 127.0.0.1:`port` (/proc/net/udp, last
/// column): datagrams that arrived while its receive queue was full. `None` if no such socket.
pub fn kernel_drops(port: u16) -> Option<u64> {
    udp_socket_row(port).map(|cols| cols.last().unwrap().parse().unwrap())
}

/// The bytes the kernel holds, not yet read, for the UDP socket bound to 127.0.0.1:`port`.
pub fn kernel_queued_bytes(port: u16) -> Option<u64> {
    udp_socket_row(port).map(|cols| {
        let (_tx, rx) = cols[4].split_once(':').unwrap();
        u64::from_str_radix(rx, 16).unwrap()
    })
}

/// The row of /proc/net/udp of the socket bound to 127.0.0.1:`port`, split in columns.
fn udp_socket_row(port: u16) -> Option<Vec<String>> {
    let table = std::fs::read_to_string("/proc/net/udp").unwrap();
    let local = format!("0100007F:{port:04X}");
    table.lines().skip(1).find_map(|l| {
        let cols: Vec<String> = l.split_whitespace().map(str::to_owned).collect();
        (cols.get(1) == Some(&local)).then_some(cols)
    })
}

/// A Python with iceoryx2 0.9.3 (`HIL_PYTHON_OLD_ICEORYX2`): a peer of another iceoryx2 version.
/// The test fails here, naming how to get it, if it is not there.
pub fn python_old_iceoryx2() -> Command {
    const ENV: &str = "HIL_PYTHON_OLD_ICEORYX2";
    let python = std::env::var(ENV).unwrap_or_else(|_| {
        panic!(
            "{ENV} is not set: run the README's test command, which makes \
             target/venv-old-iceoryx2 (tests/requirements-old-iceoryx2.txt) and sets it"
        )
    });
    let o = Command::new(&python)
        .args([
            "-c",
            "import importlib.metadata as m; print(m.version('iceoryx2'))",
        ])
        .output()
        .unwrap_or_else(|e| panic!("cannot run the Python `{python}` ({ENV}): {e}"));
    let version = String::from_utf8_lossy(&o.stdout).trim().to_owned();
    assert!(
        o.status.success() && version != "0.10.0" && !version.is_empty(),
        "the Python `{python}` ({ENV}) must have an iceoryx2 other than 0.10.0, it has `{version}`"
    );
    Command::new(python)
}

/// The tests' Python (`HIL_PYTHON`, else `python3`) as a program to start, once it is known to
/// have every one of `modules` (see [`python_with`]).
pub fn python_program(modules: &[&str]) -> String {
    let _ = python_with(modules);
    std::env::var(PYTHON_ENV).unwrap_or_else(|_| "python3".into())
}

/// The folder cargo builds into for this test (`target/debug`): the test binary lives in its
/// `deps/`.
pub fn build_dir() -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(|d| d.parent()).unwrap().to_owned()
}

/// `artifact` of the workspace package `package`, built now (`cargo build -p PACKAGE`, once per
/// package and test process): a test that needs another package's library or binary does not
/// depend on what `cargo test` happened to build before it.
pub fn built(package: &str, artifact: &str) -> std::path::PathBuf {
    static DONE: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let mut done = DONE.lock().unwrap();
    if !done.iter().any(|p| p == package) {
        let o = Command::new(env!("CARGO"))
            .args(["build", "-p", package])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "cargo build -p {package}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        done.push(package.to_owned());
    }
    let path = build_dir().join(artifact);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// The C example `examples/c/NAME.c` (or any C file) compiled with the system `cc` against
/// `libhil_ffi.so` and `ffi/include/hil.h`, into `dir`.
pub fn cc_against_ffi(source: &std::path::Path, dir: &std::path::Path) -> std::path::PathBuf {
    let lib = built("hil-ffi", "libhil_ffi.so");
    let lib_dir = lib.parent().unwrap();
    let out = dir.join(source.file_stem().unwrap());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-O2"])
        .arg(source)
        .arg(format!("-I{}", root.join("ffi/include").display()))
        .arg(format!("-L{}", lib_dir.display()))
        .arg(format!("-Wl,-rpath,{}", lib_dir.display()))
        .args(["-lhil_ffi", "-lm", "-o"])
        .arg(&out)
        .output()
        .expect("the system `cc` runs");
    assert!(
        o.status.success(),
        "cc {}: {}",
        source.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// The environment a user's controller program reads its run from (docs/contract.md), for a
/// program started by a test rather than by `hil run`.
pub fn run_env(
    d: &Domain,
    run_id: &str,
    sync: &str,
    wait: &str,
    duration: &str,
) -> Vec<(String, String)> {
    [
        ("HIL_RUN_ID", run_id.to_owned()),
        ("HIL_IOX2_PREFIX", d.prefix().to_owned()),
        ("HIL_IOX2_ROOT", format!("{}/", d.root_path().display())),
        ("HIL_SYNC", sync.to_owned()),
        ("HIL_WAIT", wait.to_owned()),
        ("HIL_DURATION", duration.to_owned()),
        ("HIL_EXE", HIL.to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect()
}

/// What `tests/peers/mcap_check.py` (the Python `mcap` package, an independent reader) says of
/// the recording `mcap`, compared with the CSV log `csv` if given; `stream`: read it as a
/// stream from its start, as a file cut short by a kill has to be.
pub fn mcap_check(mcap: &std::path::Path, csv: Option<&std::path::Path>, stream: bool) -> Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/mcap_check.py");
    let mut c = python_with(&["mcap"]);
    c.arg(script).arg(mcap);
    if let Some(csv) = csv {
        c.arg("--csv").arg(csv);
    }
    if stream {
        c.arg("--stream");
    }
    let o = c.output().unwrap();
    json_of(&o, "mcap_check.py")
}

/// `hil sim ARGS`, its log written to `dir/name`: the reference a flight of processes is
/// compared with.
pub fn sim_log(dir: &std::path::Path, name: &str, args: &[&str]) -> std::path::PathBuf {
    let out = dir.join(name);
    let o = Command::new(HIL)
        .arg("sim")
        .args(args)
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The two files are the same bytes (bit for bit), and long enough to mean it; else the first
/// line they differ at.
pub fn assert_same_file(a: &std::path::Path, b: &std::path::Path) {
    let (x, y) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(x.len() > 1000, "{} is too short", a.display());
    if x != y {
        let line = x
            .split(|c| *c == b'\n')
            .zip(y.split(|c| *c == b'\n'))
            .position(|(p, q)| p != q);
        panic!(
            "{} and {} differ (first at line {:?})",
            a.display(),
            b.display(),
            line.map(|l| l + 1)
        );
    }
}

/// A UDP port nobody uses right now (the OS picks it; the peer binds it a moment later).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A TCP port free on loopback a moment ago.
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
