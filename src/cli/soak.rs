//! `hil soak`: the free real-time rig for a long time with periodic `kill -9`s and restarts,
//! and what it cost: kills detected and recovered, steps, overruns, failsafes, memory, files.
//!
//! Each victim is killed at a random moment of its period. Everything is judged from the
//! processes' events ([`hil_record::events`]), never from their human log:
//!
//! * *detected*: the survivor that watches the victim says so (the plant's or the bridge's
//!   failsafe, the controller's or the bridge's "peer lost");
//! * *recovered*: the rig flies again after the restart, judged by the flight: the process that
//!   integrates the body (the plant, or the vehicle behind the bridge) applies fresh commands and
//!   its tracking error stays within [`RECOVERED_ERROR_M`] for [`RECOVERED_FOR`], within
//!   [`RECOVERY_DEADLINE`] of the restart.
//!
//! A kill that is not recovered is reported with why, and the whole rig is started again, so
//! that one failure does not hide every later kill.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use clap::{Args, ValueEnum};
use hil_link::ipc::IpcOptions;
use hil_loop::shutdown::Shutdown;
use hil_record::events::{EventKind, EventRecord, Status};
use hil_record::log_writer::{EndRecord, end_record_path};
use hil_supervisor::{ChildId, ChildSpec, Finished, StderrTo, Supervisor};
use serde::Serialize;
use serde_json::Value;

use super::failure::{Failure, input, runtime};
use super::flight_args::{LawArg, law_name};
use super::process_args::{iox2_root, seconds};

/// A rig flies again when its tracking error is below this (m) ...
pub const RECOVERED_ERROR_M: f64 = 0.2;
/// ... while fresh commands are applied, for this long ...
pub const RECOVERED_FOR: Duration = Duration::from_millis(500);
/// ... starting within this long after the restart.
pub const RECOVERY_DEADLINE: Duration = Duration::from_secs(15);
/// How long the survivor has to notice a death.
const DETECTION_DEADLINE: Duration = Duration::from_secs(15);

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
    hil soak --rig bridge --victims controller,bridge,vehicle --duration 600")]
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
    /// Where every process's run log, events and stderr go (default: a temporary folder,
    /// removed).
    #[arg(long, value_name = "DIR", value_parser = super::paths::output_dir)]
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

/// What a process instance's events say.
#[derive(Debug, Default, Clone)]
struct Seen {
    failsafe_entered: u64,
    failsafe_left: u64,
    longest_failsafe_ms: f64,
    peer_lost: u64,
    peer_back: u64,
    /// A new session of the peer: it was restarted.
    restarted: u64,
    rearmed: u64,
    /// The newest status.
    status: Option<Status>,
}

impl Seen {
    fn of(events: &[EventRecord]) -> Self {
        let mut s = Seen::default();
        for e in events {
            match &e.kind {
                EventKind::FailsafeEntered { .. } => s.failsafe_entered += 1,
                EventKind::FailsafeLeft { lasted_ns, .. } => {
                    s.failsafe_left += 1;
                    s.longest_failsafe_ms = s.longest_failsafe_ms.max(*lasted_ns as f64 / 1e6);
                }
                EventKind::PeerLost { .. } => s.peer_lost += 1,
                EventKind::PeerBack { .. } => s.peer_back += 1,
                EventKind::PeerRestarted { .. } => s.restarted += 1,
                EventKind::Rearmed { .. } => s.rearmed += 1,
                EventKind::Status(st) => s.status = Some(*st),
                _ => {}
            }
        }
        s
    }
}

/// One process instance of the rig.
struct Member {
    role: Role,
    id: ChildId,
    started: Instant,
    log: Option<PathBuf>,
    rss_warm_kib: Option<u64>,
    rss_last_kib: Option<u64>,
    hwm_kib: Option<u64>,
    killed: bool,
}

/// One kill and what followed.
#[derive(Debug, Clone, Serialize)]
struct Kill {
    victim: Role,
    at_s: f64,
    detected: bool,
    detect_ms: Option<f64>,
    recovered: bool,
    /// From the restart to the first moment of the flight that counts as recovered.
    recover_ms: Option<f64>,
    /// Why the kill did not count as recovered.
    #[serde(skip_serializing_if = "Option::is_none")]
    why_not: Option<String>,
    /// Whether the whole rig had to be started again after it.
    rig_restarted: bool,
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
    /// Steps and overruns of killed instances, from their last status (≤ 100 ms old).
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
    /// The criterion of `recovered`.
    recovered_when: String,
    rig_restarts: usize,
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
    let shm = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().starts_with(&ipc.prefix))
                .count()
        })
        .unwrap_or(0);
    let mut folder = 0;
    let root = ipc.root.clone().unwrap_or_else(|| "/tmp/iceoryx2/".into());
    let mut stack = vec![PathBuf::from(root)];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir)
            .into_iter()
            .flatten()
            .filter_map(Result::ok)
        {
            let name = e.file_name().to_string_lossy().into_owned();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(e.path());
            } else if name.starts_with(&ipc.prefix) {
                folder += 1;
            }
        }
    }
    shm + folder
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

/// Memory of a process now (VmRSS, VmHWM from /proc), KiB.
fn memory(pid: u32) -> (Option<u64>, Option<u64>) {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return (None, None);
    };
    let kib = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
    };
    (kib("VmRSS:"), kib("VmHWM:"))
}

struct Rig<'a> {
    args: &'a SoakArgs,
    dir: PathBuf,
    sup: Supervisor,
    members: BTreeMap<Role, Member>,
    done: Vec<(Member, Finished)>,
    counter: u64,
}

impl Rig<'_> {
    fn roles(&self) -> &'static [Role] {
        match self.args.rig {
            RigArg::Plant => &[Role::Plant, Role::Controller],
            RigArg::Bridge => &[Role::Vehicle, Role::Bridge, Role::Controller],
        }
    }

    /// The process that integrates the body: whose flight says whether the rig flies.
    fn integrator(&self) -> Role {
        match self.args.rig {
            RigArg::Plant => Role::Plant,
            RigArg::Bridge => Role::Vehicle,
        }
    }

    fn args_of(&self, role: Role, n: u64) -> (Vec<String>, Option<PathBuf>) {
        let a = self.args;
        let mut v: Vec<String> = vec![
            role.name().into(),
            "--law".into(),
            law_name(a.law).into(),
            "--sync".into(),
            "free".into(),
            "--json".into(),
            // Longer than the soak: it is the soak that ends the flight, with SIGINT.
            "--duration".into(),
            format!("{}", a.duration + 3600.0),
        ];
        if role != Role::Vehicle {
            // The vehicle speaks no iceoryx2: only its peers meet in the domain.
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
        let (vport, bport) = (a.port, a.port.wrapping_add(1));
        let log = match role {
            Role::Plant | Role::Vehicle => Some(self.dir.join(format!("{}-{n}.csv", role.name()))),
            _ => None,
        };
        if let Some(l) = &log {
            v.extend(["--out".into(), l.display().to_string()]);
            v.extend(["--decimate".into(), "10".into()]);
        }
        match role {
            Role::Vehicle => v.extend(["--link".into(), format!("udp-listen://127.0.0.1:{vport}")]),
            Role::Bridge => v.extend([
                "--link".into(),
                format!("udp://127.0.0.1:{vport}"),
                "--bind".into(),
                format!("127.0.0.1:{bport}"),
            ]),
            _ => {}
        }
        (v, log)
    }

    fn start(&mut self, role: Role) -> anyhow::Result<()> {
        self.counter += 1;
        let n = self.counter;
        let (args, log) = self.args_of(role, n);
        let exe = super::exe::hil_exe().context("cannot find the hil binary")?;
        let err = self.dir.join(format!("{}-{n}.stderr", role.name()));
        let id = self
            .sup
            .spawn(ChildSpec::new(role.name(), exe, args).stderr(StderrTo::File(err)))?;
        let m = Member {
            role,
            id,
            started: Instant::now(),
            log,
            rss_warm_kib: None,
            rss_last_kib: None,
            hwm_kib: None,
            killed: false,
        };
        if let Some(old) = self.members.insert(role, m) {
            self.retire(old);
        }
        Ok(())
    }

    /// Keeps what an instance that ended left, and writes the end record a killed one could not.
    fn retire(&mut self, m: Member) {
        let f = self.sup.finish(m.id);
        if m.killed
            && let Some(log) = &m.log
            && !end_record_path(log).exists()
            && let Ok(r) = EndRecord::of_killed(log, f.pid, libc::SIGKILL)
        {
            let _ = r.write(log);
        }
        // The instance's events beside its log, for whoever reads the soak's folder.
        let events: String = f
            .events
            .iter()
            .filter_map(|e| serde_json::to_string(e).ok())
            .map(|l| l + "\n")
            .collect();
        let n = self.done.len() + self.members.len();
        let _ = std::fs::write(
            self.dir
                .join(format!("{}-{}-{n}.events.jsonl", m.role.name(), f.pid)),
            events,
        );
        self.done.push((m, f));
    }

    fn seen(&self, role: Role) -> Seen {
        self.members
            .get(&role)
            .map(|m| self.sup.with_events(m.id, Seen::of))
            .unwrap_or_default()
    }

    /// Waits up to `limit` for `pred` on what `role` reported; the time it took (ms).
    fn wait_seen(&self, role: Role, limit: Duration, pred: impl Fn(&Seen) -> bool) -> Option<f64> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if pred(&self.seen(role)) {
                return Some(t0.elapsed().as_secs_f64() * 1e3);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    /// Waits until the rig flies, judged by the integrator's status records after `since`: for
    /// [`RECOVERED_FOR`], fresh commands applied and the tracking error within
    /// [`RECOVERED_ERROR_M`]. Ok(ms from `since` to the start of that stretch), or why not.
    fn wait_flying(&mut self, since: Instant, limit: Duration) -> Result<f64, String> {
        let who = self.integrator();
        let since_ns =
            hil_loop::clock::monotonic_ns().saturating_sub(since.elapsed().as_nanos() as u64);
        let mut why = "no status from the integrator yet".to_owned();
        while since.elapsed() < limit {
            for r in self.roles() {
                if let Some(m) = self.members.get(r)
                    && !self.sup.alive(m.id)
                {
                    return Err(self.sup.failure(m.id));
                }
            }
            let Some(m) = self.members.get(&who) else {
                return Err(format!("no {} is running", who.name()));
            };
            let statuses: Vec<(u64, Status)> = self.sup.with_events(m.id, |ev| {
                ev.iter()
                    .filter(|e| e.t_ns >= since_ns)
                    .filter_map(|e| match &e.kind {
                        EventKind::Status(s) => Some((e.t_ns, *s)),
                        _ => None,
                    })
                    .collect()
            });
            match flying_since(&statuses) {
                Ok(start_ns) => return Ok(start_ns.saturating_sub(since_ns) as f64 / 1e6),
                Err(w) => why = w,
            }
            std::thread::sleep(Duration::from_millis(20));
            self.sample_memory();
        }
        Err(format!(
            "not flying {} s after the restart: {why}",
            limit.as_secs()
        ))
    }

    fn sample_memory(&mut self) {
        for m in self.members.values_mut() {
            let (rss, hwm) = memory(self.sup.pid(m.id));
            if let Some(rss) = rss {
                // The first sample after start-up (mlockall, rings, segments) is the base.
                if m.rss_warm_kib.is_none() && m.started.elapsed() > Duration::from_secs(3) {
                    m.rss_warm_kib = Some(rss);
                }
                m.rss_last_kib = Some(rss);
            }
            if hwm.is_some() {
                m.hwm_kib = hwm;
            }
        }
    }

    fn kill9(&mut self, role: Role) {
        self.sample_memory();
        if let Some(m) = self.members.get_mut(&role) {
            self.sup.kill9(m.id);
            m.killed = true;
        }
    }

    /// Ends every member: SIGINT to the controller first, so that the integrator's last rows
    /// are of a live loop.
    fn stop_all(&mut self) {
        for r in [Role::Controller, Role::Bridge, Role::Plant, Role::Vehicle] {
            if let Some(m) = self.members.remove(&r) {
                self.sup.interrupt(m.id, Duration::from_secs(10));
                self.retire(m);
            }
        }
    }

    /// Starts every member, the integrator first.
    fn start_all(&mut self) -> anyhow::Result<()> {
        for r in self.roles() {
            self.start(*r)?;
        }
        Ok(())
    }
}

/// The first moment from which the statuses show the body flying for [`RECOVERED_FOR`]: fresh
/// commands applied (their count grows), not in failsafe, and the tracking error within
/// [`RECOVERED_ERROR_M`]. Or what is missing.
fn flying_since(statuses: &[(u64, Status)]) -> Result<u64, String> {
    let need = RECOVERED_FOR.as_nanos() as u64;
    let mut start: Option<(u64, u64)> = None;
    let mut why = "no status since the restart".to_owned();
    for (t, s) in statuses {
        let error = s.position_error_m.unwrap_or(f64::INFINITY);
        let ok = !s.failsafe && error <= RECOVERED_ERROR_M;
        if !ok {
            why = if s.failsafe {
                "no fresh commands (failsafe, or disarmed)".into()
            } else {
                format!(
                    "tracking error {error:.3} m above {RECOVERED_ERROR_M} m (z = {:.2} m)",
                    s.z_m.unwrap_or(f64::NAN)
                )
            };
            start = None;
            continue;
        }
        match start {
            None => start = Some((*t, s.commands_applied)),
            Some((t0, c0)) => {
                if s.commands_applied <= c0 {
                    why = "no fresh command applied to the body".into();
                    start = None;
                } else if t - t0 >= need {
                    return Ok(t0);
                }
            }
        }
    }
    if start.is_some() {
        why = "flying, not yet for long enough".into();
    }
    Err(why)
}

/// Who notices a victim's death, and the count of its events that says so.
fn watcher(rig: RigArg, victim: Role) -> (Role, fn(&Seen) -> u64) {
    match (rig, victim) {
        // The plant's watchdog, or the bridge's: failsafe.
        (RigArg::Plant, Role::Controller) => (Role::Plant, |s| s.failsafe_entered),
        (RigArg::Bridge, Role::Controller) => (Role::Bridge, |s| s.failsafe_entered),
        // The controller's: the plant (or the bridge in its place) is lost.
        (_, Role::Plant) | (_, Role::Bridge) => (Role::Controller, |s| s.peer_lost),
        // The bridge's: the vehicle is lost.
        (_, Role::Vehicle) => (Role::Bridge, |s| s.peer_lost),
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
        sup: Supervisor::new(),
        members: BTreeMap::new(),
        done: Vec::new(),
        counter: 0,
    };
    rig.start_all().map_err(runtime)?;
    let settle = Duration::from_secs(20);
    if let Err(why) = rig.wait_flying(Instant::now(), settle) {
        rig.stop_all();
        return Err(runtime(anyhow!(
            "the rig did not start flying within {settle:?}: {why} (logs in {})",
            dir.display()
        )));
    }
    let start = Instant::now();
    let mut moments = Moments(args.seed);
    let mut kills = Vec::new();
    let files_running = domain_files(&ipc);
    let mut files_max = files_running;
    let mut period = 0u64;
    let mut rig_restarts = 0;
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
        let (who, noticed) = watcher(args.rig, victim);
        let before = noticed(&rig.seen(who));
        // Already in its failsafe (a stall of a loaded machine just before the kill): the death
        // is noticed by the failsafe it is in.
        let already = rig.seen(who).status.is_some_and(|s| s.failsafe);
        rig.kill9(victim);
        let detect_ms = if already {
            Some(0.0)
        } else {
            rig.wait_seen(who, DETECTION_DEADLINE, |s| noticed(s) > before)
        };
        std::thread::sleep(Duration::from_millis(200));
        rig.start(victim).map_err(runtime)?;
        let restarted = Instant::now();
        let flown = rig.wait_flying(restarted, RECOVERY_DEADLINE);
        let files = domain_files(&ipc);
        files_max = files_max.max(files);
        let mut kill = Kill {
            victim,
            at_s: at,
            detected: detect_ms.is_some(),
            detect_ms,
            recovered: flown.is_ok(),
            recover_ms: flown.as_ref().ok().copied(),
            why_not: flown.as_ref().err().cloned(),
            rig_restarted: false,
            iceoryx2_files: files,
        };
        if flown.is_err() {
            // Start again from nothing, so that the next kill is of a flying rig.
            rig.stop_all();
            rig_restarts += 1;
            kill.rig_restarted = true;
            rig.start_all().map_err(runtime)?;
            if let Err(why) = rig.wait_flying(Instant::now(), settle) {
                kills.push(kill);
                rig.stop_all();
                return Err(runtime(anyhow!(
                    "the rig started again does not fly: {why} (logs in {})",
                    dir.display()
                )));
            }
        }
        if !args.json {
            eprintln!(
                "soak: {:>6.1} s: killed the {}: detected {}, {}",
                at,
                victim.name(),
                kill.detect_ms
                    .map_or("NO".into(), |t| format!("after {t:.0} ms")),
                match (&kill.recover_ms, &kill.why_not) {
                    (Some(t), _) => format!("flying again {t:.0} ms after the restart"),
                    (None, Some(why)) => format!("NOT recovered ({why}); the rig was restarted"),
                    (None, None) => "NOT recovered".into(),
                }
            );
        }
        kills.push(kill);
    }
    while args.kills.is_none()
        && start.elapsed().as_secs_f64() < args.duration
        && !shutdown.requested()
    {
        std::thread::sleep(Duration::from_millis(200));
        rig.sample_memory();
    }
    rig.sample_memory();
    rig.stop_all();

    let mut roles_fig: BTreeMap<&'static str, RoleFigures> = BTreeMap::new();
    for (m, f) in &rig.done {
        let fig = roles_fig.entry(m.role.name()).or_default();
        let seen = Seen::of(&f.events);
        fig.instances += 1;
        fig.failsafe_entries += seen.failsafe_entered;
        fig.longest_failsafe_ms = fig.longest_failsafe_ms.max(seen.longest_failsafe_ms);
        fig.peer_lost += seen.peer_lost;
        fig.peer_back += seen.peer_back;
        fig.peak_rss_kib = fig.peak_rss_kib.max(m.hwm_kib.unwrap_or(0));
        if let (Some(a), Some(b)) = (m.rss_warm_kib, m.rss_last_kib) {
            fig.max_rss_growth_kib = fig.max_rss_growth_kib.max(b as i64 - a as i64);
        }
        let report: Option<Value> = serde_json::from_slice(&f.stdout).ok();
        let (steps, overruns) = report
            .as_ref()
            .and_then(|v| steps_of(m.role, v))
            .filter(|_| !m.killed)
            .unwrap_or_else(|| {
                let s = seen.status.unwrap_or_default();
                fig.steps_from_status += s.steps;
                (s.steps, s.overruns)
            });
        fig.steps += steps;
        fig.overruns += overruns;
        if m.killed {
            fig.killed += 1;
        } else if let Some(log) = &m.log {
            let rows = EndRecord::of_killed(log, 0, 0).map(|r| r.rows).unwrap_or(0);
            // Every 10th step is logged, the first (step 0) included.
            let expected = steps / 10 + 1;
            *fig.log_rows_missing_after_sigint.get_or_insert(0) += expected.saturating_sub(rows);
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
        recovered_when: format!(
            "the body flies again within {} s of the restart: fresh commands applied and the \
             tracking error within {RECOVERED_ERROR_M} m for {} ms",
            RECOVERY_DEADLINE.as_secs(),
            RECOVERED_FOR.as_millis()
        ),
        rig_restarts,
        kills,
        roles: roles_fig,
        iceoryx2_files_before: files_before,
        iceoryx2_files_running: files_running,
        iceoryx2_files_max_during: files_max,
        iceoryx2_files_after: domain_files(&ipc),
        out_dir: args.out_dir.as_ref().map(|d| d.display().to_string()),
    };
    drop(rig);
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

/// Steps and overruns from a process's final report.
fn steps_of(role: Role, v: &Value) -> Option<(u64, u64)> {
    let p = match role {
        Role::Plant | Role::Controller => v.get("processes")?.get(role.name())?,
        Role::Bridge => return Some((v.get("states")?.as_u64()?, 0)),
        Role::Vehicle => v,
    };
    Some((p.get("steps")?.as_u64()?, p.get("overruns")?.as_u64()?))
}

fn table(r: &SoakReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "hil soak: {:.1} s, {} rig; kills: {} tried, {} detected, {} recovered ({} rig restarts); \
         iceoryx2 files: {} before, {} at most, {} after",
        r.duration_s,
        r.rig,
        r.kills_tried,
        r.kills_detected,
        r.kills_recovered,
        r.rig_restarts,
        r.iceoryx2_files_before,
        r.iceoryx2_files_max_during,
        r.iceoryx2_files_after
    );
    let _ = writeln!(s, "recovered: {}", r.recovered_when);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn st(commands: u64, error: f64, failsafe: bool) -> Status {
        Status {
            commands_applied: commands,
            position_error_m: Some(error),
            failsafe,
            ..Status::default()
        }
    }

    #[test]
    fn a_rig_flies_again_only_with_fresh_commands_and_a_small_error_for_long_enough() {
        let ms = 1_000_000;
        // Falling (no command applied): never.
        let falling: Vec<_> = (0..20).map(|k| (k * 100 * ms, st(5, 0.1, false))).collect();
        assert!(
            flying_since(&falling)
                .unwrap_err()
                .contains("no fresh command")
        );
        // Far from the reference: never.
        let far: Vec<_> = (0..20).map(|k| (k * 100 * ms, st(k, 3.0, false))).collect();
        assert!(flying_since(&far).unwrap_err().contains("tracking error"));
        // Failsafe at first, then flying from 300 ms on.
        let back: Vec<_> = (0..20)
            .map(|k| (k * 100 * ms, st(k * 100, 0.05, k < 3)))
            .collect();
        assert_eq!(flying_since(&back), Ok(300 * ms));
        // Flying, but not yet for long enough.
        assert!(flying_since(&back[..6]).is_err());
    }
}
