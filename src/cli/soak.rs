//! `hil soak`: the free real-time rig for a long time with periodic `kill -9`s and restarts,
//! and what it cost: kills detected and recovered, steps, overruns, failsafes, memory, files.
//!
//! Each victim is killed at a random moment of its period; the survivor must notice (its log
//! says so), the victim is restarted, and the survivor must see it back. A process killed with
//! no report still left its figures in its status lines (at most a second old) and its run log.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use clap::{Args, ValueEnum};
use hil_common::ipc::IpcOptions;
use hil_common::log_writer::{EndRecord, end_record_path};
use hil_common::shutdown::Shutdown;
use serde::Serialize;
use serde_json::Value;

use super::flight_args::{LawArg, law_name};
use super::process_args::{iox2_root, seconds};
use super::{Failure, input, runtime};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RigArg {
    /// `hil plant` + `hil controller`.
    Plant,
    /// `hil vehicle` + `hil bridge` (MAVLink over UDP) + `hil controller`.
    Bridge,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Plant,
    Controller,
    Bridge,
    Vehicle,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Bridge => "bridge",
            Role::Vehicle => "vehicle",
        }
    }
}

/// Run the free real-time rig for a long time, kill its processes with SIGKILL at random
/// moments and restart them, and report what survived.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil soak --duration 600 --kill-every 30            # the 10-minute soak\n  \
    hil soak --duration 40 --kill-every 1 --json       # 40 kills, controller and plant in turn\n  \
    hil soak --rig bridge --victims bridge --duration 40 --kill-every 2")]
pub struct SoakArgs {
    /// How long the soak runs (s).
    #[arg(long, default_value_t = 600.0, value_name = "S", value_parser = seconds, allow_hyphen_values = true)]
    pub duration: f64,
    /// One kill per this many seconds, at a random moment of each period.
    #[arg(long, default_value_t = 30.0, value_name = "S", value_parser = seconds, allow_hyphen_values = true)]
    pub kill_every: f64,
    /// Stop after this many kills instead of at --duration (each kill waits for the recovery
    /// of the one before, so on a loaded machine they may fall behind the schedule).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub kills: Option<u64>,
    /// Who is killed, in turn.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "controller,plant"
    )]
    pub victims: Vec<Role>,
    #[arg(long, value_enum, default_value = "plant")]
    pub rig: RigArg,
    #[arg(long, value_enum, default_value = "lqr")]
    pub law: LawArg,
    /// Seed of the kill moments.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where every process's run log and stderr go (default: a temporary folder, removed).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    #[arg(long, default_value = "hilsoak_", value_name = "PREFIX")]
    pub iox2_prefix: String,
    #[arg(long, value_name = "DIR", value_parser = iox2_root)]
    pub iox2_root: Option<String>,
    /// UDP port of the vehicle (`--rig bridge`); the bridge binds the next one, so that a
    /// restarted bridge has the address the vehicle knows.
    #[arg(long, default_value_t = 14650, value_name = "PORT", value_parser = clap::value_parser!(u16).range(1..65535), allow_hyphen_values = true)]
    pub port: u16,
    /// Print only the report, as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// What one process instance left: from its report if it ended, else from its stderr.
#[derive(Debug, Default, Clone, Serialize)]
struct Seen {
    failsafe_entered: u64,
    failsafe_left: u64,
    longest_failsafe_ms: f64,
    peer_lost: u64,
    peer_back: u64,
    /// A new session of the peer: it was restarted.
    restarted: u64,
    /// The last status line: steps, overruns, failsafe entries.
    status: Option<(u64, u64, Option<u64>)>,
    lines: u64,
}

impl Seen {
    fn read(&mut self, line: &str) {
        self.lines += 1;
        if line.contains("FAILSAFE entered") || line.contains("bridge: FAILSAFE") {
            self.failsafe_entered += 1;
        } else if line.contains("failsafe left") {
            self.failsafe_left += 1;
            if let Some(ms) = number_before(line, " ms") {
                self.longest_failsafe_ms = self.longest_failsafe_ms.max(ms);
            }
        } else if line.contains("it has stalled or died") || line.contains("no vehicle state") {
            self.peer_lost += 1;
        } else if line.contains("session (the") {
            self.restarted += 1;
        } else if line.contains("is back after")
            || line.contains("re-armed")
            || line.contains("vehicle states again")
        {
            self.peer_back += 1;
        } else if let Some(rest) = line.split("status: ").nth(1) {
            let field = |k: &str| {
                rest.split_whitespace()
                    .find_map(|w| w.strip_prefix(k))
                    .and_then(|v| v.parse::<u64>().ok())
            };
            if let (Some(s), Some(o)) = (field("steps="), field("overruns=")) {
                self.status = Some((s, o, field("failsafe_entries=")));
            }
        }
    }
}

/// The number just before `unit` in `line` (`... after 12.3 ms` → 12.3).
fn number_before(line: &str, unit: &str) -> Option<f64> {
    let head = &line[..line.rfind(unit)?];
    head.rsplit(' ').next()?.parse().ok()
}

/// One running (or finished) process of the rig.
struct Member {
    role: Role,
    child: Child,
    stdout: Option<JoinHandle<String>>,
    stderr: Option<JoinHandle<()>>,
    seen: Arc<Mutex<Seen>>,
    started: Instant,
    log: Option<PathBuf>,
    rss_warm_kib: Option<u64>,
    rss_last_kib: Option<u64>,
    hwm_kib: Option<u64>,
    killed: bool,
}

impl Member {
    fn spawn(
        role: Role,
        args: &[String],
        err_path: &Path,
        log: Option<PathBuf>,
    ) -> anyhow::Result<Self> {
        let exe = super::exe::hil_exe().context("cannot find the hil binary")?;
        let mut child = Command::new(exe)
            .arg(role.name())
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start `hil {}`", role.name()))?;
        let mut out = child.stdout.take().ok_or_else(|| anyhow!("no stdout"))?;
        let err = child.stderr.take().ok_or_else(|| anyhow!("no stderr"))?;
        let stdout = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        });
        let seen = Arc::new(Mutex::new(Seen::default()));
        let s = Arc::clone(&seen);
        let mut file = std::fs::File::create(err_path)
            .with_context(|| format!("cannot create {}", err_path.display()))?;
        let stderr = std::thread::spawn(move || {
            use std::io::Write;
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = writeln!(file, "{line}");
                if let Ok(mut s) = s.lock() {
                    s.read(&line);
                }
            }
        });
        Ok(Self {
            role,
            child,
            stdout: Some(stdout),
            stderr: Some(stderr),
            seen,
            started: Instant::now(),
            log,
            rss_warm_kib: None,
            rss_last_kib: None,
            hwm_kib: None,
            killed: false,
        })
    }

    fn seen(&self) -> Seen {
        self.seen.lock().map(|s| s.clone()).unwrap_or_default()
    }

    fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Memory of the process now (VmRSS, VmHWM from /proc).
    fn sample_memory(&mut self) {
        let Ok(text) = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())) else {
            return;
        };
        let kib = |key: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(key))
                .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
        };
        if let Some(rss) = kib("VmRSS:") {
            // The first sample after start-up (mlockall, rings, iceoryx2 segments) is the base.
            if self.rss_warm_kib.is_none() && self.started.elapsed() > Duration::from_secs(3) {
                self.rss_warm_kib = Some(rss);
            }
            self.rss_last_kib = Some(rss);
        }
        if let Some(h) = kib("VmHWM:") {
            self.hwm_kib = Some(h);
        }
    }

    fn kill9(&mut self) {
        // Safety: kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGKILL);
        }
        let _ = self.child.wait();
        self.killed = true;
    }

    /// SIGINT, then its report (None if it gave none within `grace`).
    fn stop(&mut self, grace: Duration) -> Option<Value> {
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGINT);
        }
        let deadline = Instant::now() + grace;
        while self.alive() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        if self.alive() {
            self.kill9();
        }
        self.report()
    }

    fn report(&mut self) -> Option<Value> {
        if let Some(h) = self.stderr.take() {
            let _ = h.join();
        }
        let text = self.stdout.take().and_then(|h| h.join().ok())?;
        serde_json::from_str(&text).ok()
    }
}

/// One kill and what followed.
#[derive(Debug, Clone, Serialize)]
struct Kill {
    victim: Role,
    at_s: f64,
    detected: bool,
    detect_ms: Option<f64>,
    recovered: bool,
    recover_ms: Option<f64>,
    /// iceoryx2 files of the domain once the restarted process was back.
    iceoryx2_files: usize,
}

/// Per role, over all its instances.
#[derive(Debug, Default, Clone, Serialize)]
struct RoleFigures {
    instances: u64,
    killed: u64,
    steps: u64,
    overruns: u64,
    /// Steps and overruns of killed instances, from their last status line (≤ 1 s old).
    steps_from_status: u64,
    failsafe_entries: u64,
    longest_failsafe_ms: f64,
    peer_lost: u64,
    peer_back: u64,
    peak_rss_kib: u64,
    /// Largest RSS growth of one instance from 3 s after its start to its end.
    max_rss_growth_kib: i64,
    /// Of the instances that ended on SIGINT: the rows their steps call for (every 10th step)
    /// that are not in their logs.
    log_rows_missing_after_sigint: Option<u64>,
}

#[derive(Debug, Serialize)]
struct SoakReport {
    duration_s: f64,
    rig: &'static str,
    kills_tried: usize,
    kills_detected: usize,
    kills_recovered: usize,
    kills: Vec<Kill>,
    roles: BTreeMap<&'static str, RoleFigures>,
    iceoryx2_files_before: usize,
    /// Once the rig flies, before the first kill: what every restart must come back to.
    iceoryx2_files_running: usize,
    iceoryx2_files_max_during: usize,
    iceoryx2_files_after: usize,
    out_dir: Option<String>,
}

/// Files of the domain: in /dev/shm under the prefix, and in its iceoryx2 folder.
fn domain_files(ipc: &IpcOptions) -> usize {
    ipc.config()
        .map_or(0, |c| hil_common::ipc::domain_files(&c).len())
}

/// A small deterministic generator for the kill moments (splitmix64).
struct Moments(u64);

impl Moments {
    fn next_unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Rig<'a> {
    args: &'a SoakArgs,
    dir: PathBuf,
    members: BTreeMap<Role, Member>,
    done: Vec<Member>,
    counter: u64,
}

impl Rig<'_> {
    /// The options of `role`: the flight and the loop for all, the iceoryx2 domain for all but
    /// the vehicle (it speaks none, and refuses the options).
    fn common(&self, role: Role) -> Vec<String> {
        let a = self.args;
        let mut v: Vec<String> = ["--law", law_name(a.law), "--sync", "free", "--json"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        // Longer than the soak: it is the soak that ends the flight, with SIGINT.
        v.extend(["--duration".into(), format!("{}", a.duration + 3600.0)]);
        if role != Role::Vehicle {
            v.extend([
                "--run-id".into(),
                "soak".into(),
                "--iox2-prefix".into(),
                a.iox2_prefix.clone(),
            ]);
            if let Some(root) = &a.iox2_root {
                v.extend(["--iox2-root".into(), root.clone()]);
            }
        }
        v
    }

    fn start(&mut self, role: Role) -> anyhow::Result<()> {
        self.counter += 1;
        let n = self.counter;
        let mut args = self.common(role);
        let (vport, bport) = (self.args.port, self.args.port.wrapping_add(1));
        let log = match role {
            Role::Plant | Role::Vehicle => Some(self.dir.join(format!("{}-{n}.csv", role.name()))),
            _ => None,
        };
        if let Some(l) = &log {
            args.extend(["--out".into(), l.display().to_string()]);
            args.extend(["--decimate".into(), "10".into()]);
        }
        match role {
            Role::Vehicle => {
                args.extend(["--link".into(), format!("udp-listen://127.0.0.1:{vport}")])
            }
            // A command timeout above a shared machine's scheduling hiccups (the free default,
            // 3 periods, flaps there), so that the failsafes counted are the kills'.
            Role::Bridge => args.extend([
                "--link".into(),
                format!("udp://127.0.0.1:{vport}"),
                "--bind".into(),
                format!("127.0.0.1:{bport}"),
                "--cmd-timeout".into(),
                "50ms".into(),
            ]),
            _ => {}
        }
        let err = self.dir.join(format!("{}-{n}.stderr", role.name()));
        let m = Member::spawn(role, &args, &err, log)?;
        if let Some(old) = self.members.insert(role, m) {
            self.done.push(old);
        }
        Ok(())
    }

    /// Waits up to `limit` for `pred` on what `role` has logged.
    fn wait_seen(&self, role: Role, limit: Duration, pred: impl Fn(&Seen) -> bool) -> Option<f64> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Some(m) = self.members.get(&role)
                && pred(&m.seen())
            {
                return Some(t0.elapsed().as_secs_f64() * 1e3);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    fn sample_memory(&mut self) {
        for m in self.members.values_mut() {
            m.sample_memory();
        }
    }
}

/// A count in what a process logged.
type Count = fn(&Seen) -> u64;

/// Whether a process's log says it is in its failsafe right now.
type State = fn(&Seen) -> bool;

/// Who notices a victim's death; the counts of its log that say it noticed and recovered; and
/// whether it says it is still in the failsafe a death puts it in (a stall of the loaded
/// machine may have put it there just before the kill, and then there is no new entry).
fn watcher(rig: RigArg, victim: Role) -> (Role, Count, Count, State) {
    let in_failsafe: State = |s| s.failsafe_entered > s.failsafe_left;
    let never: State = |_| false;
    let lost: Count = |s| s.peer_lost;
    let back: Count = |s| s.peer_back;
    let fs_in: Count = |s| s.failsafe_entered;
    let restarted: Count = |s| s.restarted;
    match (rig, victim) {
        // The plant's watchdog: failsafe in; then a new controller session commands it.
        (RigArg::Plant, Role::Controller) => (Role::Plant, fs_in, restarted, in_failsafe),
        // The bridge's: motors off, re-armed.
        (RigArg::Bridge, Role::Controller) => (Role::Bridge, fs_in, back, never),
        // The controller's: the plant (or the bridge in its place) silent, then a new one.
        (_, Role::Plant) | (_, Role::Bridge) => (Role::Controller, lost, restarted, never),
        // The bridge's: no vehicle state, then states again.
        (_, Role::Vehicle) => (Role::Bridge, lost, back, never),
    }
}

pub fn run(args: SoakArgs) -> Result<(), Failure> {
    let ipc = IpcOptions {
        prefix: args.iox2_prefix.clone(),
        root: args.iox2_root.clone(),
    };
    ipc.config().map_err(input)?;
    let roles: &[Role] = match args.rig {
        RigArg::Plant => &[Role::Plant, Role::Controller],
        RigArg::Bridge => &[Role::Vehicle, Role::Bridge, Role::Controller],
    };
    if let Some(v) = args.victims.iter().find(|v| !roles.contains(v)) {
        return Err(input(anyhow!(
            "--victims: `{}` is not in the `{:?}` rig",
            v.name(),
            args.rig
        )));
    }
    if args.kill_every < 0.5 {
        return Err(input(anyhow!(
            "--kill-every {} must be at least 0.5 s",
            args.kill_every
        )));
    }
    let temp = args
        .out_dir
        .is_none()
        .then(|| std::env::temp_dir().join(format!("hil-soak-{}", std::process::id())));
    let dir = args
        .out_dir
        .clone()
        .or_else(|| temp.clone())
        .ok_or_else(|| runtime(anyhow!("no folder for the logs")))?;
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("--out-dir {}", dir.display()))
        .map_err(input)?;
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let files_before = domain_files(&ipc);
    let mut rig = Rig {
        args: &args,
        dir: dir.clone(),
        members: BTreeMap::new(),
        done: Vec::new(),
        counter: 0,
    };
    for r in roles {
        rig.start(*r).map_err(runtime)?;
    }
    let settle = Duration::from_secs(20);
    let armed = match args.rig {
        RigArg::Plant => rig.wait_seen(Role::Plant, settle, |s| s.status.is_some()),
        RigArg::Bridge => rig.wait_seen(Role::Controller, settle, |s| s.status.is_some()),
    };
    if armed.is_none() {
        return Err(runtime(anyhow!(
            "the rig did not start flying within {settle:?} (logs in {})",
            dir.display()
        )));
    }
    let start = Instant::now();
    let mut moments = Moments(args.seed);
    let mut kills = Vec::new();
    let files_running = domain_files(&ipc);
    let mut files_max = files_running;
    let mut period = 0u64;
    let limit = Duration::from_secs(15);
    let more = |kills: &Vec<Kill>| match args.kills {
        Some(n) => (kills.len() as u64) < n,
        None => start.elapsed().as_secs_f64() < args.duration,
    };
    while more(&kills) && !shutdown.requested() {
        let at = (period as f64 + 0.2 + 0.6 * moments.next_unit()) * args.kill_every;
        if args.kills.is_none() && at + 1.0 > args.duration {
            break;
        }
        while start.elapsed().as_secs_f64() < at && !shutdown.requested() {
            std::thread::sleep(Duration::from_millis(50).min(Duration::from_secs_f64(
                (at - start.elapsed().as_secs_f64()).max(0.001),
            )));
            rig.sample_memory();
        }
        let victim = args.victims[period as usize % args.victims.len()];
        period += 1;
        let (who, lost, back, still) = watcher(args.rig, victim);
        let w = rig.members.get(&who).map(Member::seen).unwrap_or_default();
        let (lost0, back0) = (lost(&w), back(&w));
        if let Some(m) = rig.members.get_mut(&victim) {
            m.sample_memory();
            m.kill9();
        }
        let detect_ms = rig.wait_seen(who, limit, |s| lost(s) > lost0 || still(s));
        std::thread::sleep(Duration::from_millis(200));
        rig.start(victim).map_err(runtime)?;
        let recover_ms = rig.wait_seen(who, limit, |s| back(s) > back0);
        let files = domain_files(&ipc);
        files_max = files_max.max(files);
        kills.push(Kill {
            victim,
            at_s: at,
            detected: detect_ms.is_some(),
            detect_ms,
            recovered: recover_ms.is_some(),
            recover_ms,
            iceoryx2_files: files,
        });
        if !args.json {
            eprintln!(
                "soak: {:>6.1} s: killed the {}: detected {}, recovered {}",
                at,
                victim.name(),
                detect_ms.map_or("NO".into(), |t| format!("after {t:.0} ms")),
                recover_ms.map_or("NO".into(), |t| format!("{t:.0} ms after the restart"))
            );
        }
    }
    while args.kills.is_none()
        && start.elapsed().as_secs_f64() < args.duration
        && !shutdown.requested()
    {
        std::thread::sleep(Duration::from_millis(200));
        rig.sample_memory();
    }
    rig.sample_memory();

    // The end: SIGINT to the controller first, so the plant's last rows are of a live loop.
    let mut roles_fig: BTreeMap<&'static str, RoleFigures> = BTreeMap::new();
    let mut finals: Vec<(Member, Option<Value>)> = Vec::new();
    let order = [Role::Controller, Role::Bridge, Role::Plant, Role::Vehicle];
    for r in order {
        if let Some(mut m) = rig.members.remove(&r) {
            let v = m.stop(Duration::from_secs(10));
            finals.push((m, v));
        }
    }
    for mut m in std::mem::take(&mut rig.done) {
        let v = m.report();
        finals.push((m, v));
    }
    for (m, report) in &finals {
        let f = roles_fig.entry(m.role.name()).or_default();
        let seen = m.seen();
        f.instances += 1;
        f.failsafe_entries += seen.failsafe_entered;
        f.longest_failsafe_ms = f.longest_failsafe_ms.max(seen.longest_failsafe_ms);
        f.peer_lost += seen.peer_lost;
        f.peer_back += seen.peer_back;
        f.peak_rss_kib = f.peak_rss_kib.max(m.hwm_kib.unwrap_or(0));
        if let (Some(a), Some(b)) = (m.rss_warm_kib, m.rss_last_kib) {
            f.max_rss_growth_kib = f.max_rss_growth_kib.max(b as i64 - a as i64);
        }
        let p = report
            .as_ref()
            .and_then(|v| v.get("processes"))
            .and_then(|p| p.get(m.role.name()));
        match (m.killed, p) {
            (false, Some(p)) => {
                let steps = p["steps"].as_u64().unwrap_or(0);
                f.steps += steps;
                f.overruns += p["overruns"].as_u64().unwrap_or(0);
                if let Some(log) = &m.log {
                    let rows = EndRecord::of_killed(log, 0, 0).map(|r| r.rows).unwrap_or(0);
                    // Every 10th step is logged, the first (step 0) included.
                    let expected = steps / 10 + 1;
                    *f.log_rows_missing_after_sigint.get_or_insert(0) +=
                        expected.saturating_sub(rows);
                }
            }
            _ => {
                if m.killed {
                    f.killed += 1;
                    if let Some(log) = &m.log
                        && !end_record_path(log).exists()
                        && let Ok(r) = EndRecord::of_killed(log, m.child.id(), libc::SIGKILL)
                    {
                        let _ = r.write(log);
                    }
                }
                if let Some((s, o, _)) = seen.status {
                    f.steps += s;
                    f.overruns += o;
                    f.steps_from_status += s;
                }
            }
        }
    }
    let report = SoakReport {
        duration_s: start.elapsed().as_secs_f64(),
        rig: match args.rig {
            RigArg::Plant => "plant",
            RigArg::Bridge => "bridge",
        },
        kills_tried: kills.len(),
        kills_detected: kills.iter().filter(|k| k.detected).count(),
        kills_recovered: kills.iter().filter(|k| k.recovered).count(),
        kills,
        roles: roles_fig,
        iceoryx2_files_before: files_before,
        iceoryx2_files_running: files_running,
        iceoryx2_files_max_during: files_max,
        iceoryx2_files_after: domain_files(&ipc),
        out_dir: args.out_dir.as_ref().map(|d| d.display().to_string()),
    };
    if let Some(t) = &temp {
        let _ = std::fs::remove_dir_all(t);
    }
    if args.json {
        super::stdout::json(&report)?;
    } else {
        super::stdout::print(&table(&report))?;
    }
    Ok(())
}

fn table(r: &SoakReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "hil soak: {:.1} s, {} rig; kills: {} tried, {} detected, {} recovered; iceoryx2 files: {} before, {} at most, {} after",
        r.duration_s,
        r.rig,
        r.kills_tried,
        r.kills_detected,
        r.kills_recovered,
        r.iceoryx2_files_before,
        r.iceoryx2_files_max_during,
        r.iceoryx2_files_after
    );
    let _ = writeln!(
        s,
        "{:<11} {:>9} {:>6} {:>11} {:>9} {:>9} {:>12} {:>9} {:>12} {:>11}",
        "process",
        "instances",
        "killed",
        "steps",
        "overruns",
        "failsafes",
        "longest (ms)",
        "peer lost",
        "peak RSS KiB",
        "growth KiB"
    );
    for (role, f) in &r.roles {
        let _ = writeln!(
            s,
            "{:<11} {:>9} {:>6} {:>11} {:>9} {:>9} {:>12.1} {:>9} {:>12} {:>11}",
            role,
            f.instances,
            f.killed,
            f.steps,
            f.overruns,
            f.failsafe_entries,
            f.longest_failsafe_ms,
            f.peer_lost,
            f.peak_rss_kib,
            f.max_rss_growth_kib
        );
    }
    s
}
