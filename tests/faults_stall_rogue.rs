//! Faults that are not deaths, and input that is not the rig's, against the real `hil` binary:
//!
//! * a process stopped with SIGSTOP and resumed with SIGCONT (a stall): stale data is detected
//!   and counted, the overrun accounting stays honest, the loops go on without a burst of
//!   catch-up steps;
//! * a rogue process on the run's topics publishing bad States and RotorCommands: every sample is
//!   refused and counted once, and the lockstep trajectory stays bit for bit that of `hil sim`.
//!
//! The machine is small and shared (2 cores, tests in parallel), so no assertion is a bound on
//! performance: the stall is measured here (it is the stimulus), and every tolerance below comes
//! from counting ticks, deadlines and samples, with the load itself (the overruns the processes
//! report) in the bound where it matters.

use std::collections::VecDeque;
use std::process::Child;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hil_link::ipc::{DomainGuard, Inbox, IpcOptions, Outbox, join_domain};
use hil_link::messages::{MAX_ROTOR_SPEED, RotorCommand, State, flags};
use hil_link::state::{DPHI, PSI, VY, X, Z};
use hil_link::topics::Topics;
use hil_loop::clock::monotonic_ns;
use hil_record::events::{EventKind, EventRecord};
use serde_json::Value;

mod common;
use common::*;

// ---------------------------------------------------------------------------------------------
// The processes, and what they report.

/// A `hil` process whose stderr and events are watched; killed if the test fails before it
/// ends.
struct Proc {
    what: String,
    child: Option<Child>,
    log: Arc<Mutex<String>>,
    events: Events,
}

/// What a process left: its human log (for failure messages) and its events (what the test
/// reads).
struct Left {
    log: String,
    events: Vec<EventRecord>,
}

impl Left {
    fn named(&self, event: &str) -> Vec<&EventRecord> {
        self.events
            .iter()
            .filter(|e| e.kind.name() == event)
            .collect()
    }

    fn count(&self, event: &str) -> usize {
        self.named(event).len()
    }
}

impl std::fmt::Display for Left {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for e in self.events.iter().filter(|e| e.kind.name() != "status") {
            writeln!(f, "{e:?}")?;
        }
        f.write_str(&self.log)
    }
}

impl Proc {
    fn spawn(d: &Domain, sub: &str, args: &[&str]) -> Self {
        let (mut child, events) = d.spawn_with_events(sub, args);
        let log = watch(&mut child);
        Self {
            what: format!("hil {sub}"),
            child: Some(child),
            log,
            events,
        }
    }

    fn pid(&self) -> i32 {
        self.child.as_ref().expect("running").id() as i32
    }

    fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    /// Waits for an event named `event`.
    fn wait_for(&self, event: &str, limit: Duration) {
        assert!(
            self.events.wait_for(event, limit),
            "{}: no `{event}` event within {limit:?}:\n{}\n{}",
            self.what,
            self.events.dump(),
            self.log()
        );
    }

    /// Waits for the process and returns its `--json` report, its log and its events.
    fn finish(mut self) -> (Value, Left) {
        let out = self.child.take().unwrap().wait_with_output().unwrap();
        // The stderr reader ends with the process; give it a moment to take the last lines.
        std::thread::sleep(Duration::from_millis(50));
        let log = Left {
            log: self.log(),
            events: self.events.records(),
        };
        assert!(
            out.status.success(),
            "{} failed ({}):\n{log}",
            self.what,
            out.status
        );
        let v = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
            panic!(
                "{}: {e}: {}\n{log}",
                self.what,
                String::from_utf8_lossy(&out.stdout)
            )
        });
        (v, log)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(child) = &mut self.child {
            kill9(child);
        }
    }
}

fn signal(pid: i32, sig: i32) {
    // Safety: kill(2) of a child this test started and has not reaped.
    let rc = unsafe { libc::kill(pid, sig) };
    assert_eq!(
        rc,
        0,
        "kill({pid}, {sig}): {}",
        std::io::Error::last_os_error()
    );
}

/// Whether every thread of `pid` is stopped (state `T`, or `t` under a tracer).
fn all_threads_stopped(pid: i32) -> bool {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return false;
    };
    let mut n = 0;
    for task in tasks.filter_map(Result::ok) {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            return false;
        };
        // `pid (comm) S ...`: the comm may hold spaces and parentheses, the state follows the
        // last `)`.
        let state = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.trim_start().chars().next());
        if !matches!(state, Some('T' | 't')) {
            return false;
        }
        n += 1;
    }
    n > 0
}

/// A stall, measured by the test: every thread of the process was stopped from `stop_ns` to
/// `cont_ns` (CLOCK_MONOTONIC, the clock of the processes' loops and of `Instant`).
#[derive(Debug, Clone, Copy)]
struct Stall {
    stop_ns: u64,
    cont_ns: u64,
}

impl Stall {
    fn ns(&self) -> u64 {
        self.cont_ns - self.stop_ns
    }
    /// Whole periods in the stall.
    fn periods(&self, period_ns: u64) -> u64 {
        self.ns() / period_ns
    }
}

/// SIGSTOP, `length`, SIGCONT. The clock starts once /proc shows every thread stopped and stops
/// before SIGCONT is sent, so the process was certainly stopped for all of the measured time
/// (and a little longer: that only adds missed ticks, never removes one).
fn stall(pid: i32, length: Duration) -> Stall {
    signal(pid, libc::SIGSTOP);
    let give_up = Instant::now() + Duration::from_secs(10);
    while !all_threads_stopped(pid) {
        assert!(Instant::now() < give_up, "process {pid} did not stop");
        std::thread::sleep(Duration::from_micros(200));
    }
    let stop_ns = monotonic_ns();
    std::thread::sleep(length);
    let cont_ns = monotonic_ns();
    signal(pid, libc::SIGCONT);
    Stall { stop_ns, cont_ns }
}

fn u(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("`{key}` is not a count in {v}"))
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` is not a number in {v}"))
}

/// Checks a paced loop's own accounting from its report: every deadline of its schedule is
/// either a tick handed out or an overrun, never both and never neither.
///
/// The pacer's tick k is due at `start + k·P`; each `wait` hands out one tick and counts the
/// deadlines that passed meanwhile as overruns, and the loop resumes at the first deadline still
/// ahead. So at the end `ticks + overruns` is the index of the first deadline after the loop's
/// last activity, which puts it between
///
/// * `(w_last − start) / P` ≥ `Σ periods / P`, the wake-ups' span (`period_ns` holds the time
///   between successive wake-ups: its mean × count is that span, to the histogram's 0.1 %), and
/// * `(w_last − start + last step) / P + 1` = `Σ periods / P + (w_0 − start + last step) / P + 1`,
///   where `w_0 − start` is the first wake-up's lateness (tick 0 is due when the schedule starts).
///
/// A loop that caught up after a stall by handing out the missed ticks as steps would count no
/// overruns for them (caught by the stall check); one that handed them out *and* counted them
/// would exceed the upper bound by the whole stall. With a stall, tick 0's lateness cannot be
/// read from the report (the largest lateness is the stall), so it is allowed half the stall:
/// an honest loop is over by a scheduling delay of its first wake-up only, a dishonest one by
/// every tick of the stall.
fn assert_honest_accounting(role: &str, p: &Value, period_ns: u64, stall: Option<Stall>) {
    let ticks = u(&p["wake_late_ns"], "count");
    let overruns = u(p, "overruns");
    let periods = u(&p["period_ns"], "count");
    assert_eq!(
        periods + 1,
        ticks,
        "{role}: a period between each two ticks: {p}"
    );
    let period = period_ns as f64;
    let span = f(&p["period_ns"], "mean") * periods as f64 / period;
    let rounding = 1e-3 * span + 1.0;
    let step_max = u(&p["step_ns"], "max") as f64 / period;
    let first_wake = match stall {
        Some(s) => s.periods(period_ns) as f64 / 2.0,
        None => u(&p["wake_late_ns"], "max") as f64 / period,
    };
    let total = (ticks + overruns) as f64;
    let most = span + 1.0 + rounding + step_max + first_wake;
    println!(
        "{role}: {ticks} ticks + {overruns} overruns = {total}; its wake-ups span {span:.1} \
         periods; honest within [{:.1}, {most:.1}]",
        span - rounding
    );
    assert!(
        total >= span - rounding,
        "{role}: {ticks} ticks + {overruns} overruns < the {span:.1} periods its wake-ups span: \
         deadlines were lost from the accounting: {p}"
    );
    assert!(
        total <= most,
        "{role}: {ticks} ticks + {overruns} overruns > {most:.1} (the {span:.1} periods its \
         wake-ups span, + 1, + the longest step, + the first wake-up): some deadlines were both \
         stepped and counted missed: {p}"
    );
    if let Some(s) = stall {
        let n = s.periods(period_ns);
        // Every deadline strictly inside the stall (at least n − 1 of them) is missed, but for
        // the one the loop may have been sleeping for when it stopped: it is handed out on waking.
        assert!(
            overruns >= n.saturating_sub(2),
            "{role}: stopped for {} periods, only {overruns} overruns counted: {p}",
            n
        );
        // The wake-up after the stall came at least the whole stall after the one before it.
        assert!(
            u(&p["period_ns"], "max") >= s.ns(),
            "{role}: stopped {} ns, yet no period that long: {p}",
            s.ns()
        );
    }
}

fn ipc_of(d: &Domain) -> IpcOptions {
    let args = d.args();
    assert_eq!(
        (args[0].as_str(), args[2].as_str()),
        ("--iox2-prefix", "--iox2-root")
    );
    IpcOptions {
        prefix: args[1].clone(),
        root: Some(args[3].clone()),
    }
}

/// Every State and RotorCommand of a run a subscriber of the test's own could read.
struct Observed {
    states: Vec<State>,
    commands: Vec<RotorCommand>,
}

/// Records both topics of the run from the test's own subscribers, until told to stop. Each
/// holds 16 samples (16 ms at 1 kHz) and is read every 200 µs; a sample it misses is simply not
/// in the record (every check below holds for any subset, or says which sample it needs).
fn observe(d: &Domain, run_id: &str, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Observed> {
    let ipc = ipc_of(d);
    let run_id = run_id.to_owned();
    std::thread::spawn(move || {
        let topics = Topics::new(run_id.parse().unwrap());
        let (guard, node) = join_domain("test-observer", &run_id, &ipc).unwrap();
        let states: Inbox<State> =
            Inbox::open(&node, &topics.state(), &topics.state_event()).unwrap();
        let commands: Inbox<RotorCommand> =
            Inbox::open(&node, &topics.rotor_cmd(), &topics.rotor_cmd_event()).unwrap();
        let mut seen = Observed {
            states: Vec::with_capacity(20_000),
            commands: Vec::with_capacity(20_000),
        };
        while !stop.load(Ordering::Acquire) {
            while let Some(s) = states.receive().unwrap() {
                seen.states.push(s);
            }
            while let Some(c) = commands.receive().unwrap() {
                seen.commands.push(c);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        drop((states, commands, node, guard));
        seen
    })
}

// ---------------------------------------------------------------------------------------------
// Stalls.

const MS: u64 = 1_000_000;
/// The free rig's rates (the defaults): 1 kHz plant and control.
const PERIOD_NS: u64 = MS;
/// The default `--cmd-timeout` and `--state-timeout` of a free rig at 1 kHz: 100 ms.
const TIMEOUT_NS: u64 = 100 * MS;
const STALL: Duration = Duration::from_millis(300);
/// Samples a subscriber holds (`BUFFER` in crates/link/src/ipc.rs); older ones are overwritten.
const BUFFER: u64 = 16;

fn free_rig(d: &Domain, run_id: &str) -> (Proc, Proc) {
    let flight = [
        "--duration",
        "8",
        "--sync",
        "free",
        "--run-id",
        run_id,
        "--json",
    ];
    let ctl = Proc::spawn(d, "controller", &flight);
    let plant = Proc::spawn(d, "plant", &flight);
    plant.wait_for("armed", Duration::from_secs(60));
    // Let both loops run a while before the fault.
    std::thread::sleep(Duration::from_millis(1500));
    (plant, ctl)
}

#[test]
fn a_stopped_controller_sends_the_plant_to_failsafe_and_is_counted_honestly_when_it_wakes() {
    let d = Domain::new();
    let run_id = "stall-ctl";
    let (plant, ctl) = free_rig(&d, run_id);
    let stop = Arc::new(AtomicBool::new(false));
    let observer = observe(&d, run_id, Arc::clone(&stop));
    std::thread::sleep(Duration::from_millis(300));
    let st = stall(ctl.pid(), STALL);
    std::thread::sleep(Duration::from_millis(1000));
    stop.store(true, Ordering::Release);
    let seen = observer.join().unwrap();
    let (pv, plant_log) = plant.finish();
    let (cv, ctl_log) = ctl.finish();
    let p = &pv["processes"]["plant"];
    let c = &cv["processes"]["controller"];
    let n = st.periods(PERIOD_NS);
    println!(
        "controller stopped {:.1} ms ({n} periods); observed {} States, {} commands\n\
         plant: {p}\ncontroller: {c}",
        st.ns() as f64 / 1e6,
        seen.states.len(),
        seen.commands.len()
    );

    // The flight goes on to its end.
    assert_eq!(p["ended"], "completed", "{plant_log}");
    assert_eq!(u(p, "steps"), 8000);
    assert!(
        matches!(c["ended"].as_str(), Some("end-of-run" | "completed")),
        "{ctl_log}"
    );
    assert_eq!(u(p, "rejected_samples"), 0);
    assert_eq!(u(c, "rejected_samples"), 0);

    // The commands around the stall. A stopped controller publishes nothing; the observer saw
    // the last command before the stall and the first after it (the next in the sequence).
    let commands = &seen.commands;
    assert!(
        !commands
            .iter()
            .any(|m| (st.stop_ns..=st.cont_ns).contains(&m.publish_ns)),
        "a stopped controller published"
    );
    let before = commands
        .iter()
        .rfind(|m| m.publish_ns < st.stop_ns)
        .expect("a command before the stall");
    let after = *commands
        .iter()
        .find(|m| m.publish_ns > st.cont_ns)
        .expect("a command after the stall");
    assert_eq!(after.seq, before.seq + 1, "the observer missed the wake-up");

    // Answered nothing stale: a command names the State it answers and when the controller read
    // it (publication − compute time), so its age at reading is in the message itself.
    let session = commands[0].session;
    for m in commands {
        assert_eq!(m.session, session, "one controller session: {m:?}");
        let age = (m.publish_ns - m.compute_ns).saturating_sub(m.state_publish_ns);
        assert!(
            age <= TIMEOUT_NS,
            "command {} answers a State {age} ns old when read (timeout {TIMEOUT_NS} ns): {m:?}",
            m.seq
        );
    }

    // The plant went to failsafe and came out of it. A command published before the stall is
    // fresh for TIMEOUT at most, and only a fresh command ends a failsafe: so once a State
    // published later than TIMEOUT into the stall is flagged FAILSAFE, every State after it up
    // to the end of the stall is too, and that one failsafe began no later than the first of
    // them and ended after the last.
    let entries = u(p, "failsafe_entries");
    let exits = u(p, "failsafe_exits");
    assert!(entries >= 1 && exits >= 1, "{p}");
    assert!(
        entries - exits <= 1,
        "at most the last failsafe still open: {p}"
    );
    assert!(
        plant_log.count("failsafe_entered") >= 1 && plant_log.count("failsafe_left") >= 1,
        "{plant_log}"
    );
    let in_failsafe: Vec<&State> = seen
        .states
        .iter()
        .filter(|s| s.publish_ns > st.stop_ns + TIMEOUT_NS && s.publish_ns <= st.cont_ns)
        .skip_while(|s| s.flags & flags::FAILSAFE == 0)
        .collect();
    assert!(
        !in_failsafe.is_empty(),
        "the observer saw no FAILSAFE State during the stall"
    );
    assert!(
        in_failsafe.iter().all(|s| s.flags & flags::FAILSAFE != 0),
        "the plant left failsafe while no fresh command could exist"
    );
    let spanned = in_failsafe.last().unwrap().publish_ns - in_failsafe[0].publish_ns;
    // The same from the report alone: the failsafe began within TIMEOUT of the last fresh
    // command (itself fresh no later than TIMEOUT into the stall), at the plant's next tick;
    // the plant's ticks are a period apart but for those it missed (its overruns), give or
    // take a tick at each end.
    let slack = 2 * TIMEOUT_NS + (u(p, "overruns") + 4) * PERIOD_NS;
    let longest = u(p, "longest_failsafe_ns");
    println!(
        "longest failsafe {longest} ns; the failsafe States span {spanned} ns of the {} ns stall",
        st.ns()
    );
    assert!(
        longest >= spanned && longest >= st.ns().saturating_sub(slack),
        "the stall lasted {} ns, its failsafe States span {spanned} ns, the longest failsafe \
         only {longest} ns: {p}",
        st.ns()
    );

    // What the controller found on waking. States published during the stall are read after
    // SIGCONT, so those published more than TIMEOUT before it are older than the timeout when
    // read, and none of them is answered (`after` is the first answer after the stall): each
    // is counted stale (read, superseded or too old) or dropped (overwritten in the 16-sample
    // subscriber before it was read: a gap in the plant's sequence), never both. Publication
    // times grow with the sequence number, so these are the consecutive States from the first
    // one published after SIGSTOP to `last_old`.
    let first_unread = seen
        .states
        .iter()
        .find(|s| s.publish_ns > st.stop_ns)
        .expect("a State published during the stall")
        .seq;
    let last_old = seen
        .states
        .iter()
        .rfind(|s| s.seq < after.state_seq && s.publish_ns + TIMEOUT_NS < st.cont_ns)
        .expect("a State published well before SIGCONT")
        .seq;
    let unanswerable = (last_old + 1).saturating_sub(first_unread);
    // Of them, those among the 15 before the one answered cannot have been overwritten (the
    // drain that read the answered State, or an earlier one, read them): stale.
    let found_stale = (last_old + 1).saturating_sub(first_unread.max(after.state_seq + 1 - BUFFER));
    println!(
        "on waking: {unanswerable} States too old to answer, {found_stale} of them read (stale)"
    );
    assert!(
        u(c, "stale_states") >= found_stale,
        "{found_stale} States were stale when the controller read them, it counted {}: {c}",
        u(c, "stale_states")
    );
    assert!(
        u(c, "stale_states") + u(c, "dropped_samples") >= unanswerable,
        "{unanswerable} States published in the stall were too old to answer; stale + dropped \
         = {}: {c}",
        u(c, "stale_states") + u(c, "dropped_samples")
    );
    if found_stale == 0 {
        // The controller first read so long after SIGCONT that the plant had refilled its
        // subscriber with fresh States: nothing it read was stale.
        println!("note: the controller's first read came too late to find a stale State");
    }

    // The controller's loop: the stall counted as overruns, tick by tick, and nothing stepped
    // twice. The plant's loop was not stopped, and accounts for its schedule as well.
    assert_honest_accounting("controller", c, PERIOD_NS, Some(st));
    assert_honest_accounting("plant", p, PERIOD_NS, None);
    let wall = f(&pv, "loop_wall_time_s") * 1e9 / PERIOD_NS as f64;
    assert!(
        (u(p, "steps") + u(p, "overruns")) as f64 <= wall + 1e-6,
        "plant: steps + overruns beyond its loop's wall time × rate ({wall:.1}): {p}"
    );
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn a_stopped_plant_is_reported_lost_then_back_and_its_loop_skips_the_stall_without_a_burst() {
    let d = Domain::new();
    let (plant, ctl) = free_rig(&d, "stall-plant");
    let st = stall(plant.pid(), STALL);
    let (pv, plant_log) = plant.finish();
    let (cv, ctl_log) = ctl.finish();
    let p = &pv["processes"]["plant"];
    let c = &cv["processes"]["controller"];
    println!(
        "plant stopped {:.1} ms ({} periods)\nplant: {p}\ncontroller: {c}",
        st.ns() as f64 / 1e6,
        st.periods(PERIOD_NS)
    );

    // The controller noticed the silence, said so, and said when the plant came back (the
    // controller is not stopped: it sees the silence as it happens).
    let lost = ctl_log
        .named("peer_lost")
        .into_iter()
        .find(|e| e.t_ns > st.stop_ns)
        .unwrap_or_else(|| panic!("no peer_lost after the plant stopped:\n{ctl_log}"))
        .t_ns;
    assert!(
        ctl_log.named("peer_back").iter().any(|e| e.t_ns > lost),
        "no peer_back after the peer_lost:\n{ctl_log}"
    );
    // Going silent is a lost plant, counted.
    assert!(u(c, "peer_lost") >= 1, "{c}");
    assert_eq!(u(c, "rejected_samples"), 0);

    // The plant's loop: the stall counted as overruns, the missed ticks skipped, not stepped
    // back to back (the simulated time pauses with the process). Its steps are fixed by the
    // flight, so a burst would show as a loop shorter than steps + overruns periods.
    assert_eq!(p["ended"], "completed", "{plant_log}");
    assert_eq!(u(p, "steps"), 8000);
    assert_honest_accounting("plant", p, PERIOD_NS, Some(st));
    let wall = f(&pv, "loop_wall_time_s") * 1e9 / PERIOD_NS as f64;
    assert!(
        (u(p, "steps") + u(p, "overruns")) as f64 <= wall + 1e-6,
        "plant: steps + overruns beyond its loop's wall time × rate ({wall:.1}): {p}"
    );
    // On waking, its last command was long too old: failsafe, left at the next fresh command.
    assert!(
        u(p, "failsafe_entries") >= 1 && u(p, "failsafe_exits") >= 1,
        "{p}"
    );
    assert_eq!(u(p, "rejected_samples"), 0);
    assert_honest_accounting("controller", c, PERIOD_NS, None);
    assert!(
        matches!(c["ended"].as_str(), Some("end-of-run" | "completed")),
        "{ctl_log}"
    );
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

// ---------------------------------------------------------------------------------------------
// A rogue on the topics.
//
// What the rig can and cannot defend against. iceoryx2 has no authentication: any process of
// the same user that finds the domain (its prefix and folder) and the run id can publish on
// `hil/<run-id>/state` and `hil/<run-id>/rotor_cmd`, and it can read both, so it learns the
// plant's and the controller's sessions and sequence numbers. Same-user processes are trusted;
// what the rig refuses is input no genuine peer sends:
//
// * values that are not finite or not physical (`check()`): refused, `rejected_samples`;
// * a State marked invalid, or not newer than one already taken from its session (a replay):
//   stale, `stale_states`;
// * a command answering another plant session, a State older than the one the plant awaits or
//   has applied, or a State never published, or not newer than one already taken from its
//   controller session (a replay): stale, `stale_commands`;
// * free and triggered only: a sample older than the timeout (lockstep has no clock to be late
//   against: the plant is the clock, and a flat-out run has no deadline).
//
// What it cannot refuse: a well-formed sample under a new session (that is what a restarted
// peer looks like), or under the peer's session with a sequence number ahead of the peer's
// (then the peer's own samples look like replays). In lockstep such a command, answering the
// awaited State first, would be applied. A State under a new session is what a restarted plant
// sends: the controller follows it and answers; the plant then refuses the answer as another
// plant's, so the loop is safe and the refusal is counted there. This test sends only samples
// that are bad by the rules above.

/// The test process as a rogue plant and a rogue controller: it reads both topics and
/// publishes on both.
struct Rogue<N> {
    states_in: Inbox<State>,
    cmds_in: Inbox<RotorCommand>,
    states_out: Outbox<State>,
    cmds_out: Outbox<RotorCommand>,
    // After the ports, before the guard: the guard removes the domain's file once no node is
    // left.
    _node: N,
    _guard: DomainGuard,
    plant_session: Option<u64>,
    controller_session: Option<u64>,
    /// The genuine samples seen lately, oldest first.
    states: VecDeque<State>,
    cmds: VecDeque<RotorCommand>,
}

fn rogue(d: &Domain, run_id: &str) -> Rogue<impl Sized> {
    let topics = Topics::new(run_id.parse().unwrap());
    let (guard, node) = join_domain("test-rogue", run_id, &ipc_of(d)).unwrap();
    Rogue {
        states_in: Inbox::open(&node, &topics.state(), &topics.state_event()).unwrap(),
        cmds_in: Inbox::open(&node, &topics.rotor_cmd(), &topics.rotor_cmd_event()).unwrap(),
        states_out: Outbox::open(&node, &topics.state(), &topics.state_event()).unwrap(),
        cmds_out: Outbox::open(&node, &topics.rotor_cmd(), &topics.rotor_cmd_event()).unwrap(),
        _node: node,
        _guard: guard,
        plant_session: None,
        controller_session: None,
        states: VecDeque::new(),
        cmds: VecDeque::new(),
    }
}

/// A rig ahead of the rogue by this many States between two samples.
const SETTLE_STATES: u64 = 2;

impl<N> Rogue<N> {
    /// Takes what arrived; keeps the genuine samples (the rogue's own come back to it, but they
    /// are never newer than a genuine one of the same session, or not well formed).
    fn pump(&mut self) {
        while let Some(s) = self.states_in.receive().unwrap() {
            let plant = *self.plant_session.get_or_insert(s.session);
            let newer = self.states.back().is_none_or(|b| s.seq > b.seq);
            if s.session == plant && newer && s.check().is_ok() && s.flags & flags::INVALID == 0 {
                if self.states.len() == 4096 {
                    self.states.pop_front();
                }
                self.states.push_back(s);
            }
        }
        while let Some(c) = self.cmds_in.receive().unwrap() {
            let Some(plant) = self.plant_session else {
                continue;
            };
            if c.state_session != plant || c.check().is_err() {
                continue;
            }
            let controller = *self.controller_session.get_or_insert(c.session);
            let newer = self.cmds.back().is_none_or(|b| c.seq > b.seq);
            if c.session == controller && newer {
                if self.cmds.len() == 4096 {
                    self.cmds.pop_front();
                }
                self.cmds.push_back(c);
            }
        }
    }

    fn newest_state(&self) -> Option<State> {
        self.states.back().copied()
    }

    /// Waits until the rig has gone on: a genuine command answering a State at least `after`,
    /// and a genuine State newer than the one it answers. Then, in lockstep, the controller has
    /// taken every State up to the one answered (`a`) and the plant has applied `g`.
    /// Returns `(g, a)`.
    fn settle(&mut self, after: u64) -> (RotorCommand, State) {
        let give_up = Instant::now() + Duration::from_secs(20);
        loop {
            self.pump();
            if let (Some(g), Some(newest)) = (self.cmds.back().copied(), self.newest_state())
                && g.state_seq >= after
                && newest.seq > g.state_seq
                && let Some(a) = self.states.iter().rev().find(|s| s.seq <= g.state_seq)
            {
                return (g, *a);
            }
            assert!(Instant::now() < give_up, "the rig made no progress");
            std::thread::sleep(Duration::from_micros(500));
        }
    }
}

impl<N> Rogue<N> {
    /// Waits for a genuine command answering a State published after `t_ns`.
    fn answered_after(&mut self, t_ns: u64) {
        let give_up = Instant::now() + Duration::from_secs(20);
        loop {
            self.pump();
            if self.cmds.back().is_some_and(|g| g.state_publish_ns > t_ns) {
                return;
            }
            assert!(Instant::now() < give_up, "the rig made no progress");
            std::thread::sleep(Duration::from_micros(500));
        }
    }
}

/// One bad sample, and the event that says it was refused.
struct Bad<T> {
    kind: &'static str,
    sample: T,
    /// The event the receiving process must raise.
    says: Says,
}

/// A `rejected` or `stale` event of `role`, with `what` (a prefix of it), `why` and `total`.
#[derive(Debug, Clone)]
struct Says {
    role: &'static str,
    stale: bool,
    what: String,
    why: Option<String>,
    total: u64,
}

impl Says {
    fn matches(&self, e: &EventRecord) -> bool {
        match &e.kind {
            EventKind::Rejected { what, why, total } if !self.stale => {
                what.starts_with(&self.what)
                    && *total == self.total
                    && self.why.as_ref().is_none_or(|w| why == w)
            }
            EventKind::Stale { what, total } if self.stale => {
                what.starts_with(&self.what) && *total == self.total
            }
            _ => false,
        }
    }
}

/// Waits for an event of `events` that `says` describes.
fn wait_for_event(events: &Events, says: &Says, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if events.records().iter().any(|e| says.matches(e)) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

fn refused(role: &'static str, what: &str, field: &str, why: &str, total: u64) -> Says {
    Says {
        role,
        stale: false,
        what: what.into(),
        why: Some(format!("the value `{field}` is {why}")),
        total,
    }
}

fn stale(role: &'static str, what: &str, total: u64) -> Says {
    Says {
        role,
        stale: true,
        what: what.into(),
        why: None,
        total,
    }
}

#[test]
fn a_rogue_publishing_bad_states_and_commands_is_refused_and_counted_and_lockstep_still_equals_sim()
{
    let dir = tempfile::tempdir().unwrap();
    let (plant_csv, sim_csv) = (dir.path().join("plant.csv"), dir.path().join("sim.csv"));
    // The default rates: every State is a control tick, so in lockstep the plant publishes
    // State k + 1 only once it has applied the answer to State k.
    let flight = ["--law", "lqr", "--duration", "10"];
    let o = std::process::Command::new(HIL)
        .arg("sim")
        .args(flight)
        .args(["--out", sim_csv.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let d = Domain::new();
    let run_id = "rogue";
    let rig = ["--sync", "lockstep", "--run-id", run_id, "--json"];
    let ctl = Proc::spawn(&d, "controller", &[&flight[..], &rig[..]].concat());
    // Paced at real time, so the flight lasts its 10 s while the rogue works.
    let plant = Proc::spawn(
        &d,
        "plant",
        &[
            &flight[..],
            &rig[..],
            &["--realtime", "--out", plant_csv.to_str().unwrap()],
        ]
        .concat(),
    );
    plant.wait_for("peer_found", Duration::from_secs(60));

    let mut r = rogue(&d, run_id);
    let limit = Duration::from_secs(10);
    let mut after = 0;
    let (mut sent_rejected, mut sent_stale) = ((0, 0), (0, 0)); // (to the plant, to the controller)
    let total = |n: &mut u64| {
        *n += 1;
        *n
    };

    // Commands, each a genuine one `g` the plant has applied, spoiled one way. Under the
    // controller's own session and sequence number: only the spoiling tells them apart.
    for i in 0..11 {
        let (g, _) = r.settle(after);
        let newest = r.newest_state().unwrap();
        after = newest.seq + SETTLE_STATES;
        let mut c = g;
        let bad = match i {
            0..=5 => {
                let (w, value, why) = [
                    (0, f64::NAN, "not finite"),
                    (1, f64::INFINITY, "not finite"),
                    (2, f64::NEG_INFINITY, "not finite"),
                    (3, -1.0, "out of range"),
                    (0, 1e300, "out of range"),
                    (1, MAX_ROTOR_SPEED * 1.0001, "out of range"),
                ][i];
                c.omega[w] = value;
                let n = total(&mut sent_rejected.0);
                Bad {
                    kind: "a non-finite or impossible rotor speed",
                    sample: c,
                    says: refused("plant", "RotorCommand", &format!("w{}", w + 1), why, n),
                }
            }
            6 => {
                c.state_session ^= 1;
                Bad {
                    kind: "an answer to another plant session",
                    sample: c,
                    says: stale(
                        "plant",
                        "RotorCommand (another plant's)",
                        total(&mut sent_stale.0),
                    ),
                }
            }
            7 => {
                c.state_seq -= 1;
                Bad {
                    kind: "an answer to an older State than the one applied",
                    sample: c,
                    says: stale(
                        "plant",
                        "RotorCommand (answering no State awaited)",
                        total(&mut sent_stale.0),
                    ),
                }
            }
            8 => {
                c.state_seq += 1_000_000_000;
                Bad {
                    kind: "an answer to a State never published",
                    sample: c,
                    says: stale(
                        "plant",
                        "RotorCommand (answering no State awaited)",
                        total(&mut sent_stale.0),
                    ),
                }
            }
            _ => {
                // A replay, spoiled to answer the newest State: if that is the one the plant
                // awaits, only the sequence number tells it from the controller's answer (it
                // is refused as a replay); if the plant has moved on, it answers an older State.
                if i == 10 {
                    c.seq -= 5;
                }
                c.state_seq = newest.seq;
                c.state_publish_ns = newest.publish_ns;
                c.omega = c.omega.map(|w| w * 1.01);
                Bad {
                    kind: "a replayed sequence number",
                    sample: c,
                    says: stale("plant", "RotorCommand (", total(&mut sent_stale.0)),
                }
            }
        };
        r.cmds_out.send(bad.sample).unwrap();
        r.cmds_out.notify().unwrap();
        assert!(
            wait_for_event(&plant.events, &bad.says, limit),
            "the plant did not refuse {} ({:?}) with {:?}:\n{}",
            bad.kind,
            bad.sample,
            bad.says,
            plant.events.dump()
        );
    }

    // States, each a genuine one `a` the controller has taken, spoiled one way.
    for i in 0..13 {
        let (_, a) = r.settle(after);
        after = r.newest_state().unwrap().seq + SETTLE_STATES;
        let mut s = a;
        let bad = match i {
            0..=8 => {
                let why = match i {
                    0 => {
                        s.x[VY] = f64::NAN;
                        ("vy", "not finite")
                    }
                    1 => {
                        s.x[Z] = f64::INFINITY;
                        ("z", "not finite")
                    }
                    2 => {
                        s.x[PSI] = f64::NEG_INFINITY;
                        ("psi", "not finite")
                    }
                    3 => {
                        s.x[X] = 1e300;
                        ("x", "out of range")
                    }
                    4 => {
                        s.x[DPHI] = 2e4;
                        ("dphi", "out of range")
                    }
                    5 => {
                        s.omega[2] = f64::NAN;
                        ("w3", "not finite")
                    }
                    6 => {
                        s.omega[0] = -5.0;
                        ("w1", "out of range")
                    }
                    7 => {
                        s.sim_time = f64::NAN;
                        ("sim_time", "not finite")
                    }
                    _ => {
                        s.sim_time = -1.0;
                        ("sim_time", "out of range")
                    }
                };
                let n = total(&mut sent_rejected.1);
                Bad {
                    kind: "a non-finite or impossible State",
                    sample: s,
                    says: refused("controller", "State", why.0, why.1, n),
                }
            }
            9 => {
                s.flags |= flags::INVALID;
                Bad {
                    kind: "a State marked invalid",
                    sample: s,
                    says: stale(
                        "controller",
                        "State (marked invalid)",
                        total(&mut sent_stale.1),
                    ),
                }
            }
            10 => Bad {
                kind: "a repeated State",
                sample: s,
                says: stale("controller", "State", total(&mut sent_stale.1)),
            },
            11 => {
                s.seq -= 3;
                s.x[X] += 1.0;
                Bad {
                    kind: "an old sequence number",
                    sample: s,
                    says: stale("controller", "State", total(&mut sent_stale.1)),
                }
            }
            _ => {
                // Another session: a restarted plant, for all the controller can tell. It
                // answers; the plant refuses the answer as another plant's.
                s.session ^= 1;
                Bad {
                    kind: "a State of another plant session",
                    sample: s,
                    says: stale(
                        "plant",
                        "RotorCommand (another plant's)",
                        total(&mut sent_stale.0),
                    ),
                }
            }
        };
        r.states_out.send(bad.sample).unwrap();
        r.states_out.notify().unwrap();
        let by = if bad.says.role == "plant" {
            &plant
        } else {
            &ctl
        };
        assert!(
            wait_for_event(&by.events, &bad.says, limit),
            "{} did not refuse {} ({:?}) with {:?}:\n{}",
            by.what,
            bad.kind,
            bad.sample,
            bad.says,
            by.events.dump()
        );
    }
    // The rig took the last one in its stride too; then the rogue leaves, mid-flight.
    r.settle(after);
    let last = r.newest_state().unwrap();
    drop(r);
    assert!(
        last.sim_time < 9.0,
        "the flight nearly ended before the rogue was done (t = {})",
        last.sim_time
    );

    let (pv, plant_log) = plant.finish();
    let (cv, ctl_log) = ctl.finish();
    let p = &pv["processes"]["plant"];
    let c = &cv["processes"]["controller"];
    println!("sent (plant, controller): rejected {sent_rejected:?}, stale {sent_stale:?}");
    println!("plant: {p}\ncontroller: {c}");

    // Every sample refused and counted once, by the rule it broke.
    assert_eq!(u(p, "rejected_samples"), sent_rejected.0, "{p}");
    assert_eq!(u(p, "stale_commands"), sent_stale.0, "{p}");
    assert_eq!(u(c, "rejected_samples"), sent_rejected.1, "{c}");
    assert_eq!(u(c, "stale_states"), sent_stale.1, "{c}");
    // The controller followed the other session and came back (two switches), and answered it
    // once beyond the 10 001 genuine States. The plant refused that answer before its sequence
    // bookkeeping, so the controller's next command shows a gap of one there.
    assert_eq!(ctl_log.count("peer_restarted"), 2, "{ctl_log}");
    assert_eq!(u(c, "steps"), 10_002, "{c}");
    assert_eq!(u(c, "dropped_samples"), 0, "{c}");
    assert_eq!(u(p, "dropped_samples"), 1, "{p}");
    // No rogue command got as far as the plant's session bookkeeping.
    assert_eq!(plant_log.count("peer_restarted"), 0, "{plant_log}");

    // The trajectory is unaffected: the lockstep log is `hil sim`'s, byte for byte.
    assert_eq!(pv["log_rows"], 10_001);
    assert_eq!(p["ended"], "completed");
    let (got, want) = (
        std::fs::read(&plant_csv).unwrap(),
        std::fs::read(&sim_csv).unwrap(),
    );
    assert!(want.len() > 1000);
    if got != want {
        let line = got
            .split(|b| *b == b'\n')
            .zip(want.split(|b| *b == b'\n'))
            .position(|(a, b)| a != b);
        panic!(
            "the rogue changed the trajectory: plant.csv and sim.csv differ (first at line {:?})",
            line.map(|l| l + 1)
        );
    }
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

/// The free rig has a clock, so a sample can be too old: samples whose only fault is their
/// publication time, a second in the past, under a session of their own (so that no other rule
/// refuses them first). Genuine samples turn stale too on a loaded machine, so the counters are
/// at least what was sent; that the rogue's were refused is shown by what did not happen.
#[test]
fn in_a_free_rig_rogue_samples_published_too_long_ago_are_refused_as_stale() {
    let dir = tempfile::tempdir().unwrap();
    let plant_csv = dir.path().join("plant.csv");
    let d = Domain::new();
    let run_id = "rogue-free";
    let flight = [
        "--duration",
        "8",
        "--sync",
        "free",
        "--run-id",
        run_id,
        "--json",
    ];
    let ctl = Proc::spawn(&d, "controller", &flight);
    let plant = Proc::spawn(
        &d,
        "plant",
        &[&flight[..], &["--out", plant_csv.to_str().unwrap()]].concat(),
    );
    plant.wait_for("armed", Duration::from_secs(60));
    let mut r = rogue(&d, run_id);
    // Distinct from any rotor speed this flight commands (about 213 rad/s), below the limit.
    let rogue_omega = [250.0; 4];
    let sent = 5;
    for _ in 0..sent {
        let (g, a) = r.settle(0);
        let newest = r.newest_state().unwrap();
        let long_ago = monotonic_ns() - 1_000_000_000;
        let mut c = g;
        c.session ^= 1;
        c.publish_ns = long_ago;
        c.state_seq = newest.seq;
        c.state_publish_ns = newest.publish_ns;
        c.omega = rogue_omega;
        r.cmds_out.send(c).unwrap();
        r.cmds_out.notify().unwrap();
        let mut s = a;
        s.session ^= 1;
        s.publish_ns = long_ago;
        let sent_at = monotonic_ns();
        r.states_out.send(s).unwrap();
        r.states_out.notify().unwrap();
        // Until the controller answers a genuine State published after this one: that was the
        // newest of the drain that read this one (or of a later drain), so the controller is
        // back on the genuine session before the next rogue State.
        r.answered_after(sent_at);
    }
    drop(r);
    let (pv, plant_log) = plant.finish();
    let (cv, ctl_log) = ctl.finish();
    let p = &pv["processes"]["plant"];
    let c = &cv["processes"]["controller"];
    println!("plant: {p}\ncontroller: {c}");
    assert_eq!(p["ended"], "completed", "{plant_log}");

    // Each one read was counted stale (so were any genuine samples the load made late). A
    // controller behind its inbox under load loses its oldest samples, counted as dropped (seen:
    // 2, a rogue State among them): a dropped rogue State is never read, so it is not counted.
    let dropped = u(c, "dropped_samples");
    assert!(u(p, "stale_commands") >= sent, "{p}");
    assert!(u(c, "stale_states") >= sent.saturating_sub(dropped), "{c}");
    assert_eq!(u(p, "rejected_samples"), 0);
    assert_eq!(u(c, "rejected_samples"), 0);
    // The controller took each State it read for a restarted plant (two switches: to it and
    // back) and never answered one: an answer would have come back to the plant as another
    // plant's.
    let restarts = ctl_log.count("peer_restarted") as u64;
    assert!(
        restarts.is_multiple_of(2)
            && restarts <= 2 * sent
            && restarts >= 2 * sent.saturating_sub(dropped),
        "{restarts} restarts for {sent} rogue States, {dropped} samples dropped: {ctl_log}"
    );
    assert!(
        !plant_log.events.iter().any(|e| matches!(&e.kind,
            EventKind::Stale { what, .. } if what.contains("another plant's"))),
        "{plant_log}"
    );
    // The plant never applied a rogue command: no step of the log flew its rotor speeds.
    assert_eq!(u(p, "dropped_log_rows"), 0);
    let rows = hil_record::runlog::read_file(&plant_csv).unwrap();
    assert_eq!(rows.len(), 8001);
    assert!(
        !rows.iter().any(|row| row.w == rogue_omega),
        "a rogue command was applied"
    );
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}
