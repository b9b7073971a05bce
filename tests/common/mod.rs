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

    pub fn records(&self) -> Vec<hil_common::events::EventRecord> {
        hil_common::events::read_records(&std::fs::read_to_string(&self.path).unwrap_or_default())
    }

    /// The records named `event` so far.
    pub fn named(&self, event: &str) -> Vec<hil_common::events::EventRecord> {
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
    let table = std::fs::read_to_string("/proc/net/udp").unwrap();
    let local = format!("0100007F:{port:04X}");
    table.lines().skip(1).find_map(|l| {
        let cols: Vec<&str> = l.split_whitespace().collect();
        (cols.get(1) == Some(&local.as_str())).then(|| cols.last().unwrap().parse().unwrap())
    })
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
