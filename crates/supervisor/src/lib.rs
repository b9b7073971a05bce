//! The one supervisor of the rig: every command that starts processes (`hil run`, `hil soak`,
//! `hil bench`) starts, watches, stops and kills them here, and learns what happened in them
//! from their events, never from their human log.
//!
//! Each child gets a pipe on its descriptor 3 and `HIL_EVENTS=/dev/fd/3` in its environment:
//! the processes of this rig write their events there, one JSON object per line
//! ([`hil_record::events`]); a program of the user's may too. The supervisor reads them on a thread
//! per child, with its final report (stdout) and its stderr (forwarded, written to a file or
//! kept), so that no pipe fills while another child is waited for. Dropping the supervisor
//! kills every child still running: nothing is left behind.
//!
//! Owns: the processes of a run, seen from outside. It knows the events' format (`hil-record`)
//! and nothing else of the rig: it never opens a transport or steps a loop, so a program of the
//! user's, in any language, is supervised like ours.
//!
//! ```no_run
//! use std::time::Duration;
//! use hil_supervisor::{ChildSpec, StderrTo, Supervisor};
//!
//! let mut sup = Supervisor::new();
//! let plant = sup
//!     .spawn(ChildSpec::new("plant", "hil", ["plant", "--json"]).stderr(StderrTo::Keep))
//!     .unwrap();
//! while sup.status(plant).is_none() {
//!     let failsafes = sup.count(plant, |e| e.kind.name() == "failsafe_entered");
//!     std::thread::sleep(Duration::from_millis(100));
//! }
//! let done = sup.finish(plant);
//! println!("{}", String::from_utf8_lossy(&done.stdout));
//! ```

use std::collections::VecDeque;
use std::ffi::OsString;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use thiserror::Error;

use hil_record::events::{EVENTS_ENV, EventKind, EventRecord};

/// The descriptor a child writes its events to.
pub const EVENTS_FD: i32 = 3;
/// Lines of stderr kept per child for a failure message.
const TAIL_LINES: usize = 20;

#[derive(Debug, Error)]
pub enum SupervisorError {
    #[error("cannot start the {role} (`{program}`): {source}")]
    Spawn {
        role: String,
        program: String,
        source: std::io::Error,
    },
    #[error("cannot create the events pipe of the {role}: {source}")]
    Pipe {
        role: String,
        source: std::io::Error,
    },
    #[error("cannot create {path}: {source}")]
    StderrFile {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Where a child's stderr goes (a tail of it is kept in every case).
pub enum StderrTo {
    /// Each line to this function (`hil run` prints it with the child's name in front).
    Forward(Box<dyn Fn(&str) + Send>),
    /// Into this file.
    File(PathBuf),
    /// Kept whole, for [`Finished::stderr`].
    Keep,
}

/// How to start one child.
pub struct ChildSpec {
    pub role: String,
    pub program: PathBuf,
    pub args: Vec<OsString>,
    pub env: Vec<(OsString, OsString)>,
    pub stderr: StderrTo,
    /// Set between fork and exec, so that every thread of the child has it: for programs
    /// without real-time options of their own.
    pub cpu: Option<usize>,
    pub fifo_priority: Option<i32>,
}

impl ChildSpec {
    pub fn new<I, S>(role: &str, program: impl Into<PathBuf>, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        Self {
            role: role.to_owned(),
            program: program.into(),
            args: args.into_iter().map(Into::into).collect(),
            env: Vec::new(),
            stderr: StderrTo::Keep,
            cpu: None,
            fifo_priority: None,
        }
    }

    pub fn stderr(mut self, to: StderrTo) -> Self {
        self.stderr = to;
        self
    }

    pub fn env(mut self, key: impl Into<OsString>, value: impl Into<OsString>) -> Self {
        self.env.push((key.into(), value.into()));
        self
    }

    /// Pins the child to `cpu` and, if given, runs it under SCHED_FIFO at `fifo`, from before
    /// its first instruction. A refused priority is not fatal ([`Supervisor::fifo_granted`]).
    pub fn pinned(mut self, cpu: usize, fifo: Option<i32>) -> Self {
        self.cpu = Some(cpu);
        self.fifo_priority = fifo;
        self
    }
}

impl Supervised {
    fn reaped(&mut self, block: bool) {
        if let Some((status, cpu_ns)) = reap(self.child.id(), block) {
            self.status = Some(status);
            self.usage = Some(Usage {
                cpu_ns,
                wall_ns: self.started.elapsed().as_nanos() as u64,
            });
        }
    }
}

/// A child of the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChildId(usize);

struct Supervised {
    role: String,
    child: Child,
    started: Instant,
    stdout: Option<JoinHandle<Vec<u8>>>,
    stderr: Option<JoinHandle<Vec<u8>>>,
    events_reader: Option<JoinHandle<()>>,
    events: Arc<Mutex<Vec<EventRecord>>>,
    tail: Arc<Mutex<VecDeque<String>>>,
    status: Option<ExitStatus>,
    /// What it cost, from `wait4` once it was reaped.
    usage: Option<Usage>,
    killed: bool,
}

/// What an ended child cost: its CPU time (all its threads, user and system, as getrusage
/// counts it) and its wall time from the spawn to its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Usage {
    pub cpu_ns: u64,
    pub wall_ns: u64,
}

fn timeval_ns(t: libc::timeval) -> u64 {
    (t.tv_sec.max(0) as u64) * 1_000_000_000 + (t.tv_usec.max(0) as u64) * 1_000
}

/// Reaps `pid` if it has ended (waits for it if `block`), with its resource usage: std's
/// `Child::try_wait` would reap it without, and a reaped pid cannot be asked again.
fn reap(pid: u32, block: bool) -> Option<(ExitStatus, u64)> {
    let mut status = 0;
    // SAFETY: a zeroed rusage is a valid value to be written into.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let flags = if block { 0 } else { libc::WNOHANG };
    loop {
        // SAFETY: wait4 on our own child, with valid out-pointers.
        let r = unsafe { libc::wait4(pid as libc::pid_t, &mut status, flags, &mut ru) };
        if r == pid as libc::pid_t {
            let cpu = timeval_ns(ru.ru_utime) + timeval_ns(ru.ru_stime);
            return Some((ExitStatus::from_raw(status), cpu));
        }
        if r == -1 && std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR) {
            continue;
        }
        return None;
    }
}

/// What a child left once it ended.
#[derive(Debug, Clone)]
pub struct Finished {
    pub role: String,
    pub pid: u32,
    pub status: Option<ExitStatus>,
    /// Whether the supervisor killed it with SIGKILL.
    pub killed: bool,
    /// Its whole stdout (the processes of the rig print their JSON report there).
    pub stdout: Vec<u8>,
    /// Its whole stderr, with [`StderrTo::Keep`]; empty otherwise.
    pub stderr: Vec<u8>,
    pub stderr_tail: Vec<String>,
    pub events: Vec<EventRecord>,
    /// Its CPU and wall time, if it was reaped here.
    pub usage: Option<Usage>,
}

impl Finished {
    /// The error its `ended` event gave, if it failed and said why.
    pub fn error(&self) -> Option<&str> {
        self.events.iter().rev().find_map(|e| match &e.kind {
            EventKind::Ended {
                error: Some(msg), ..
            } => Some(msg.as_str()),
            _ => None,
        })
    }
}

/// Starts, watches and stops the processes of a rig. See the [module docs](self).
#[derive(Default)]
pub struct Supervisor {
    children: Vec<Supervised>,
}

fn pipe() -> std::io::Result<(OwnedFd, OwnedFd)> {
    let mut fds = [0i32; 2];
    // SAFETY: `fds` has room for the two descriptors pipe2 writes.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: pipe2 just returned these two descriptors, owned by nobody else.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

fn lines_into(
    pipe: impl Read + Send + 'static,
    tail: Arc<Mutex<VecDeque<String>>>,
    to: StderrTo,
) -> Result<JoinHandle<Vec<u8>>, SupervisorError> {
    let mut file = match &to {
        StderrTo::File(path) => {
            Some(
                File::create(path).map_err(|source| SupervisorError::StderrFile {
                    path: path.clone(),
                    source,
                })?,
            )
        }
        _ => None,
    };
    Ok(std::thread::spawn(move || {
        let mut kept = Vec::new();
        for line in BufReader::new(pipe).lines().map_while(Result::ok) {
            match &to {
                StderrTo::Forward(f) => f(&line),
                StderrTo::File(_) => {
                    if let Some(f) = file.as_mut() {
                        let _ = writeln!(f, "{line}");
                    }
                }
                StderrTo::Keep => {
                    kept.extend_from_slice(line.as_bytes());
                    kept.push(b'\n');
                }
            }
            if let Ok(mut t) = tail.lock() {
                if t.len() == TAIL_LINES {
                    t.pop_front();
                }
                t.push_back(line);
            }
        }
        kept
    }))
}

impl Supervisor {
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts a child.
    pub fn spawn(&mut self, spec: ChildSpec) -> Result<ChildId, SupervisorError> {
        let role = spec.role.clone();
        let (events_read, events_write) = pipe().map_err(|source| SupervisorError::Pipe {
            role: role.clone(),
            source,
        })?;
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .env(EVENTS_ENV, format!("/dev/fd/{EVENTS_FD}"))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        for (k, v) in &spec.env {
            cmd.env(k, v);
        }
        let write_fd = std::os::fd::AsRawFd::as_raw_fd(&events_write);
        let cpu = spec.cpu;
        let fifo = spec.fifo_priority;
        // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET only writes inside it.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        if let Some(c) = cpu {
            unsafe { libc::CPU_SET(c, &mut set) };
        }
        let param = libc::sched_param {
            sched_priority: fifo.unwrap_or(0),
        };
        // SAFETY: the closure runs between fork and exec and only makes system calls on values
        // copied in before the fork; it neither allocates nor locks.
        unsafe {
            cmd.pre_exec(move || {
                if write_fd == EVENTS_FD {
                    // dup2 onto itself would keep close-on-exec: clear it instead.
                    if libc::fcntl(EVENTS_FD, libc::F_SETFD, 0) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                } else if libc::dup2(write_fd, EVENTS_FD) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if cpu.is_some()
                    && libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
                if fifo.is_some() {
                    libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
                }
                Ok(())
            });
        }
        let mut child = cmd.spawn().map_err(|source| SupervisorError::Spawn {
            role: role.clone(),
            program: spec.program.display().to_string(),
            source,
        })?;
        // Our copy of the write end is closed here, so that the reader sees the end of the
        // pipe when the child (the last writer) is gone.
        drop(events_write);
        let tail = Arc::new(Mutex::new(VecDeque::new()));
        let stdout = child.stdout.take().map(|mut out| {
            std::thread::spawn(move || {
                let mut v = Vec::new();
                let _ = out.read_to_end(&mut v);
                v
            })
        });
        let stderr = match child.stderr.take() {
            Some(err) => Some(lines_into(err, Arc::clone(&tail), spec.stderr)?),
            None => None,
        };
        let events = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&events);
        let events_reader = std::thread::spawn(move || {
            for line in BufReader::new(File::from(events_read))
                .lines()
                .map_while(Result::ok)
            {
                // A line that is not a record (a foreign program's, a cut one) is skipped.
                if let Ok(rec) = serde_json::from_str::<EventRecord>(&line)
                    && let Ok(mut v) = sink.lock()
                {
                    v.push(rec);
                }
            }
        });
        self.children.push(Supervised {
            role,
            child,
            started: Instant::now(),
            stdout,
            stderr,
            events_reader: Some(events_reader),
            events,
            tail,
            status: None,
            usage: None,
            killed: false,
        });
        Ok(ChildId(self.children.len() - 1))
    }

    fn get(&self, id: ChildId) -> &Supervised {
        &self.children[id.0]
    }

    fn get_mut(&mut self, id: ChildId) -> &mut Supervised {
        &mut self.children[id.0]
    }

    pub fn role(&self, id: ChildId) -> &str {
        &self.get(id).role
    }

    pub fn pid(&self, id: ChildId) -> u32 {
        self.get(id).child.id()
    }

    pub fn started(&self, id: ChildId) -> Instant {
        self.get(id).started
    }

    /// Its exit status, once it has ended (without waiting).
    pub fn status(&mut self, id: ChildId) -> Option<ExitStatus> {
        let c = self.get_mut(id);
        if c.status.is_none() {
            c.reaped(false);
        }
        c.status
    }

    /// What the child cost, once it has ended (`None` while it runs).
    pub fn usage(&mut self, id: ChildId) -> Option<Usage> {
        self.status(id);
        self.get(id).usage
    }

    pub fn alive(&mut self, id: ChildId) -> bool {
        self.status(id).is_none()
    }

    /// Sends `sig` to a child still running.
    pub fn signal(&mut self, id: ChildId, sig: i32) {
        if self.alive(id) {
            // SAFETY: kill(2) on our own child's pid, which has not been reaped yet.
            unsafe {
                libc::kill(self.pid(id) as i32, sig);
            }
        }
    }

    /// SIGKILL, and waits for it to be gone.
    pub fn kill9(&mut self, id: ChildId) {
        if self.alive(id) {
            self.signal(id, libc::SIGKILL);
            let c = self.get_mut(id);
            c.killed = true;
            c.reaped(true);
        }
    }

    /// Waits up to `grace` for the child to end on its own, then sends SIGTERM and waits 5 s,
    /// then kills it.
    pub fn stop(&mut self, id: ChildId, grace: Duration) {
        self.wait_for(id, grace);
        if self.alive(id) {
            self.signal(id, libc::SIGTERM);
            self.wait_for(id, Duration::from_secs(5));
        }
        self.kill9(id);
    }

    /// Sends SIGINT and waits up to `grace` for the child to end, then kills it.
    pub fn interrupt(&mut self, id: ChildId, grace: Duration) {
        self.signal(id, libc::SIGINT);
        self.wait_for(id, grace);
        self.kill9(id);
    }

    /// Waits up to `limit` for the child to end; whether it has.
    pub fn wait_for(&mut self, id: ChildId, limit: Duration) -> bool {
        let deadline = Instant::now() + limit;
        while self.alive(id) {
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    /// The child's events so far, shown to `f`.
    pub fn with_events<T>(&self, id: ChildId, f: impl FnOnce(&[EventRecord]) -> T) -> T {
        match self.get(id).events.lock() {
            Ok(v) => f(&v),
            Err(_) => f(&[]),
        }
    }

    /// How many of the child's events so far `pred` accepts.
    pub fn count(&self, id: ChildId, pred: impl Fn(&EventRecord) -> bool) -> usize {
        self.with_events(id, |ev| ev.iter().filter(|e| pred(e)).count())
    }

    /// The newest of the child's events that `pred` accepts.
    pub fn last(&self, id: ChildId, pred: impl Fn(&EventRecord) -> bool) -> Option<EventRecord> {
        self.with_events(id, |ev| ev.iter().rev().find(|e| pred(e)).cloned())
    }

    /// Whether SCHED_FIFO holds in the child now.
    pub fn fifo_granted(&self, id: ChildId) -> bool {
        // SAFETY: a plain query of another process's policy.
        unsafe { libc::sched_getscheduler(self.pid(id) as libc::pid_t) == libc::SCHED_FIFO }
    }

    /// Everything the child left; kills it first if it still runs.
    pub fn finish(&mut self, id: ChildId) -> Finished {
        self.kill9(id);
        let c = self.get_mut(id);
        let join =
            |h: Option<JoinHandle<Vec<u8>>>| h.and_then(|h| h.join().ok()).unwrap_or_default();
        let stdout = join(c.stdout.take());
        let stderr = join(c.stderr.take());
        if let Some(h) = c.events_reader.take() {
            let _ = h.join();
        }
        Finished {
            role: c.role.clone(),
            pid: c.child.id(),
            status: c.status,
            killed: c.killed,
            stdout,
            stderr,
            stderr_tail: c
                .tail
                .lock()
                .map(|t| t.iter().cloned().collect())
                .unwrap_or_default(),
            events: c.events.lock().map(|v| v.clone()).unwrap_or_default(),
            usage: c.usage,
        }
    }

    /// Once the child has ended, waits (up to a second) for its last events to be read: the
    /// reader sees the end of the pipe when the child is gone.
    fn settle_events(&mut self, id: ChildId) {
        if self.alive(id) {
            return;
        }
        let deadline = Instant::now() + Duration::from_secs(1);
        let c = self.get_mut(id);
        while c.events_reader.as_ref().is_some_and(|h| !h.is_finished())
            && Instant::now() < deadline
        {
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Why a child that failed failed, in one line: its exit, and the error its `ended` event
    /// gave (or, from a program that gives no events, the last line of its stderr).
    pub fn failure(&mut self, id: ChildId) -> String {
        self.settle_events(id);
        let status = self.status(id);
        let c = self.get(id);
        let why = c
            .events
            .lock()
            .ok()
            .and_then(|v| {
                v.iter().rev().find_map(|e| match &e.kind {
                    EventKind::Ended {
                        error: Some(msg), ..
                    } => Some(msg.clone()),
                    _ => None,
                })
            })
            .or_else(|| c.tail.lock().ok().and_then(|t| t.back().cloned()))
            .unwrap_or_default();
        let status = match status {
            Some(s) => match s.signal() {
                Some(sig) => format!("killed by signal {sig}"),
                None => s.to_string(),
            },
            None => "still running".into(),
        };
        format!("the {} process failed ({status}): {why}", c.role)
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        for i in 0..self.children.len() {
            self.kill9(ChildId(i));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_s_events_stdout_and_exit_are_collected() {
        let mut sup = Supervisor::new();
        let script = r#"echo '{"t_ns":1,"role":"x","pid":1,"event":"armed","sim_time":0.0}' >&3
echo 'not a record' >&3
echo report
echo oops >&2
echo '{"t_ns":2,"role":"x","pid":1,"event":"ended","how":"error","error":"it broke"}' >&3
exit 3"#;
        let id = sup
            .spawn(ChildSpec::new("x", "/bin/sh", ["-c", script]))
            .unwrap();
        assert!(sup.wait_for(id, Duration::from_secs(10)));
        assert_eq!(sup.status(id).and_then(|s| s.code()), Some(3));
        let msg = sup.failure(id);
        assert!(
            msg.contains("the x process failed") && msg.contains("it broke"),
            "{msg}"
        );
        let done = sup.finish(id);
        assert_eq!(done.events.len(), 2);
        assert_eq!(done.error(), Some("it broke"));
        assert_eq!(done.stdout, b"report\n");
        assert_eq!(done.stderr, b"oops\n");
        assert!(!done.killed);
    }

    #[test]
    fn a_child_still_running_is_killed_when_the_supervisor_goes() {
        let mut sup = Supervisor::new();
        let id = sup
            .spawn(ChildSpec::new("sleeper", "/bin/sleep", ["30"]))
            .unwrap();
        let pid = sup.pid(id) as i32;
        drop(sup);
        // SAFETY: signal 0 only asks whether the pid exists (reaped: it does not).
        assert_ne!(unsafe { libc::kill(pid, 0) }, 0);
    }

    #[test]
    fn an_ended_child_s_cpu_time_is_its_own_and_a_sleeper_s_is_near_none() {
        let mut sup = Supervisor::new();
        // A busy loop of the shell (some hundreds of ms of CPU), and a sleeper beside it.
        let busy = sup
            .spawn(ChildSpec::new(
                "busy",
                "/bin/sh",
                ["-c", "i=0; while [ $i -lt 300000 ]; do i=$((i+1)); done"],
            ))
            .unwrap();
        let sleeper = sup
            .spawn(ChildSpec::new("sleeper", "/bin/sleep", ["0.3"]))
            .unwrap();
        assert!(sup.usage(busy).is_none() || !sup.alive(busy));
        assert!(sup.wait_for(busy, Duration::from_secs(60)));
        assert!(sup.wait_for(sleeper, Duration::from_secs(60)));
        let (b, s) = (sup.usage(busy).unwrap(), sup.usage(sleeper).unwrap());
        // The loop's CPU time is most of its life; the sleeper's a small part of its 0.3 s.
        assert!(b.cpu_ns > 0 && b.cpu_ns <= b.wall_ns + 10_000_000, "{b:?}");
        assert!(s.wall_ns >= 300_000_000, "{s:?}");
        assert!(s.cpu_ns < s.wall_ns / 2, "{s:?}");
        assert!(b.cpu_ns > s.cpu_ns, "{b:?} {s:?}");
        assert_eq!(sup.finish(busy).usage, Some(b));
    }

    #[test]
    fn a_program_that_does_not_exist_is_an_error_naming_it() {
        let mut sup = Supervisor::new();
        let err = sup
            .spawn(ChildSpec::new("ghost", "/nonexistent/prog", ["a"]))
            .err()
            .unwrap();
        assert!(err.to_string().contains("/nonexistent/prog"), "{err}");
    }
}
