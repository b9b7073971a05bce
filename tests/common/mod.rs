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
