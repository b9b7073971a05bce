//! The benchmark's report: the JSON shape, the table on stdout, the ratios.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use hdrhistogram::Histogram;
use hil_loop::histogram::LatencySummary;
use serde::Serialize;
use serde_json::Value;

use crate::case::Case;
use crate::machine::Machine;
use crate::runner::CaseResult;

/// The percentiles of a histogram in ns, the shape of every `*_ns` in the JSON.
pub fn summary(h: Option<&Histogram<u64>>) -> LatencySummary {
    h.map(LatencySummary::of).unwrap_or_default()
}

#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    pub rate_hz: f64,
    pub duration_s: f64,
    pub cpus: (usize, usize),
    /// Bridge cases (if any): the CPUs of (bridge, vehicle); the controller's is `cpus.1`.
    pub bridge_cpus: Option<(usize, usize)>,
    pub rt_priority: Option<i32>,
    pub cpu_dma_latency: Option<i32>,
    /// What the plant and the controller of the first case were granted.
    pub granted: Value,
}

/// One case: what it is, and either its figures or why it has none.
#[derive(Debug, Clone, Serialize)]
pub struct CaseReport {
    pub name: String,
    pub law: String,
    pub sync: String,
    pub wait: String,
    /// `iceoryx2`, `udp`, `uds`, or `bridge` (controller → bridge → MAVLink over UDP → vehicle
    /// and back, lockstep).
    pub transport: String,
    /// An `external` case: the user's controller program that ran in the controller's place.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller_cmd: Option<String>,
    /// The model flown in the quadrotor's place (`hil bench --fmu`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// Why the case failed (null if it did not): it then has no figures, and the other cases
    /// were measured all the same.
    pub error: Option<String>,
    /// The figures, at the case's top level in the JSON; absent from a failed case.
    #[serde(flatten)]
    pub figures: Option<CaseFigures>,
}

/// What a case measured.
#[derive(Debug, Clone, Serialize)]
pub struct CaseFigures {
    /// Controller steps (commands sent).
    pub steps: u64,
    /// The controller loop's missed ticks (free: against its deadlines).
    pub overruns: u64,
    pub plant_steps: u64,
    pub plant_overruns: u64,
    pub dropped_samples: u64,
    pub stale_samples: u64,
    pub rejected_samples: u64,
    pub failsafe_entries: u64,
    pub loop_allocations: [Option<u64>; 2],
    /// SCHED_FIFO asked for (never for spin while RT throttling is on).
    pub fifo: bool,
    pub compute_ns: LatencySummary,
    /// State published → the command answering it received, at the plant. A bridge case: at the
    /// vehicle, state sent on the wire → the command answering it received and decoded (the
    /// whole round trip controller → bridge → UDP → vehicle → bridge → controller).
    pub latency_ns: LatencySummary,
    /// Controller: free, lateness after its deadline; triggered and lockstep, State published →
    /// read.
    pub wake_late_ns: LatencySummary,
    pub period_ns: LatencySummary,
    pub plant_wake_late_ns: LatencySummary,
    /// The plant's turn (receive, step its body or model, publish): what an FMU costs beside
    /// the quadrotor. Lockstep: from its start to the end of its step, the round trip included.
    pub plant_step_ns: LatencySummary,
    /// A bridge case: at the bridge, vehicle state received → the command answering it sent (the
    /// iceoryx2 round trip through the controller, and the bridge's decoding and encoding);
    /// empty in the other cases.
    pub bridge_latency_ns: LatencySummary,
    /// CPU time of each process over the case (user + system, every thread, from its start to
    /// its end, as `wait4` reported it), by role: `plant`, `controller` (a bridge case:
    /// `vehicle`, `bridge`, `controller`).
    pub cpu_ns: BTreeMap<String, u64>,
    /// The case's wall time: the longest-lived of its processes, from its start to its end.
    pub wall_ns: u64,
    /// Plant steps per second of its loop (lockstep: as fast as the round trips go).
    pub steps_per_s: f64,
    /// State → command p50 against the flat-out raw iceoryx2 round trip's p50 of the same run.
    pub vs_floor_p50: Option<f64>,
    /// Against the raw round trip paced at the case's rate with the case's wait (free and
    /// triggered), of the same run.
    pub vs_paced_floor_p50: Option<f64>,
}

impl CaseFigures {
    /// A process's CPU time over the case as a share of one core (0.25: a quarter).
    pub fn core_share(&self, role: &str) -> Option<f64> {
        let cpu = *self.cpu_ns.get(role)?;
        (self.wall_ns > 0).then(|| cpu as f64 / self.wall_ns as f64)
    }
}

/// What the rig is measured against, in the same run.
#[derive(Debug, Clone, Serialize)]
pub struct Floor {
    /// The raw iceoryx2 round trip of the same payloads, busy-polling, back to back.
    pub round_trip_ns: LatencySummary,
    /// How many of those per second.
    pub round_trips_per_s: f64,
    /// The same round trip paced at the cases' rate with each of their waits, by `RATE/WAIT`.
    pub paced_round_trip_ns: BTreeMap<String, LatencySummary>,
    /// A bare loop sleeping to absolute deadlines: its wake-up lateness.
    pub timer_loop_wake_late_ns: LatencySummary,
}

/// One of the performance goals (issue 13), judged from this run's own figures.
#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    /// What is compared, e.g. `lqr/triggered/spin p50 / lqr/lockstep/spin p50`.
    pub what: String,
    pub value: f64,
    /// Met when `value <= limit` (or `>=` for a floor-relative rate: `at_least`).
    pub limit: f64,
    pub at_least: bool,
    pub met: bool,
}

/// A baseline's latency against the same case on iceoryx2.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    pub baseline: String,
    pub iceoryx2: String,
    pub p50: f64,
    pub p99: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub machine: Machine,
    pub settings: Settings,
    pub cases: Vec<CaseReport>,
    pub floor: Floor,
    pub ratios: Vec<Ratio>,
    /// The goals this run's cases can judge, met or not.
    pub goals: Vec<Goal>,
}

impl BenchReport {
    /// The cases that failed.
    pub fn failed(&self) -> impl Iterator<Item = &CaseReport> {
        self.cases.iter().filter(|c| c.error.is_some())
    }
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or(0)
}

impl CaseReport {
    pub fn new(r: &CaseResult) -> Self {
        let figures = match &r.bridge {
            Some(bridge) => CaseFigures::bridged(r, bridge),
            None => CaseFigures::new(r),
        };
        Self::of(&r.case, None, Some(figures))
    }

    /// A case that failed, with its error.
    pub fn failed(case: &Case, error: String) -> Self {
        Self::of(case, Some(error), None)
    }

    fn of(case: &Case, error: Option<String>, figures: Option<CaseFigures>) -> Self {
        Self {
            name: case.name(),
            // Every program of the user's is `external` (its name says which of them).
            law: if case.controller_cmd.is_some() {
                "external".into()
            } else {
                case.law.clone()
            },
            sync: case.sync.clone(),
            wait: case.wait.clone(),
            transport: case.transport.clone(),
            controller_cmd: case.controller_cmd.as_ref().map(|c| c.line.clone()),
            model: case.model.clone(),
            error,
            figures,
        }
    }
}

impl CaseFigures {
    fn new(r: &CaseResult) -> Self {
        let p = &r.plant["processes"]["plant"];
        let c = &r.controller["processes"]["controller"];
        // A program of the user's that printed no report: its steps are the commands the plant
        // heard from it.
        let steps = c["steps"]
            .as_u64()
            .unwrap_or_else(|| u(&p["controller_compute_ns"]["count"]));
        Self {
            steps,
            overruns: u(&c["overruns"]),
            plant_steps: u(&p["steps"]),
            plant_overruns: u(&p["overruns"]),
            dropped_samples: u(&p["dropped_samples"]) + u(&c["dropped_samples"]),
            stale_samples: u(&p["stale_commands"]) + u(&c["stale_states"]),
            rejected_samples: u(&p["rejected_samples"]) + u(&c["rejected_samples"]),
            failsafe_entries: u(&p["failsafe_entries"]),
            loop_allocations: [
                p["loop_allocations"].as_u64(),
                c["loop_allocations"].as_u64(),
            ],
            fifo: r.fifo,
            compute_ns: summary(r.hist.get("compute_ns")),
            latency_ns: summary(r.hist.get("latency_ns")),
            wake_late_ns: summary(r.hist.get("wake_late_ns")),
            period_ns: summary(r.hist.get("period_ns")),
            plant_wake_late_ns: summary(r.hist.get("plant_wake_late_ns")),
            plant_step_ns: summary(r.hist.get("plant_step_ns")),
            bridge_latency_ns: LatencySummary::default(),
            cpu_ns: cpu(r),
            wall_ns: wall(r),
            steps_per_s: r.plant["steps_per_s"].as_f64().unwrap_or(0.0),
            vs_floor_p50: None,
            vs_paced_floor_p50: None,
        }
    }

    /// A bridge case: the vehicle in the plant's columns, the bridge's counters with the
    /// controller's. Frames the decoders dropped count as dropped, but `unused` ones (a
    /// HEARTBEAT, say: expected, not a loss); stale time stamps as stale.
    fn bridged(r: &CaseResult, b: &Value) -> Self {
        let v = &r.plant;
        let c = &r.controller["processes"]["controller"];
        let lost = |d: &Value| {
            [
                "malformed",
                "bad_crc",
                "other_system",
                "bad_value",
                "too_long",
            ]
            .iter()
            .map(|k| u(&d[*k]))
            .sum::<u64>()
        };
        Self {
            steps: u(&c["steps"]),
            overruns: u(&c["overruns"]),
            plant_steps: u(&v["steps"]),
            plant_overruns: 0,
            dropped_samples: u(&c["dropped_samples"]) + lost(&b["drops"]) + lost(&v["drops"]),
            stale_samples: u(&c["stale_states"])
                + u(&b["stale_commands"])
                + u(&b["drops"]["stale_time"])
                + u(&v["drops"]["stale_time"]),
            rejected_samples: u(&c["rejected_samples"]) + u(&b["rejected_commands"]),
            failsafe_entries: u(&b["failsafe_entries"]) + u(&b["state_timeouts"]),
            loop_allocations: [
                b["loop_allocations"].as_u64(),
                c["loop_allocations"].as_u64(),
            ],
            fifo: r.fifo,
            compute_ns: summary(r.hist.get("compute_ns")),
            latency_ns: summary(r.hist.get("latency_ns")),
            wake_late_ns: summary(r.hist.get("wake_late_ns")),
            period_ns: summary(r.hist.get("period_ns")),
            plant_wake_late_ns: LatencySummary::default(),
            plant_step_ns: LatencySummary::default(),
            bridge_latency_ns: summary(r.hist.get("bridge_latency_ns")),
            cpu_ns: cpu(r),
            wall_ns: wall(r),
            steps_per_s: v["summary"]["steps_per_s"]
                .as_f64()
                .or_else(|| v["steps_per_s"].as_f64())
                .unwrap_or(0.0),
            vs_floor_p50: None,
            vs_paced_floor_p50: None,
        }
    }
}

fn cpu(r: &CaseResult) -> BTreeMap<String, u64> {
    r.usage
        .iter()
        .map(|(role, u)| (role.clone(), u.cpu_ns))
        .collect()
}

fn wall(r: &CaseResult) -> u64 {
    r.usage.values().map(|u| u.wall_ns).max().unwrap_or(0)
}

fn ratio(x: u64, y: u64) -> Option<f64> {
    (y > 0).then(|| x as f64 / y as f64)
}

/// Each case's p50 against the floors of the same run: the flat-out one, and the one paced at
/// its rate with its wait (free and triggered cases).
pub fn against_floor(cases: &mut [CaseReport], floor: &Floor, rate_hz: f64) {
    for c in cases.iter_mut() {
        let paced = (c.sync != "lockstep")
            .then(|| {
                floor
                    .paced_round_trip_ns
                    .get(&crate::floor::paced_key(rate_hz, &c.wait))
            })
            .flatten();
        if let Some(f) = &mut c.figures {
            f.vs_floor_p50 = ratio(f.latency_ns.p50, floor.round_trip_ns.p50);
            f.vs_paced_floor_p50 = paced.and_then(|p| ratio(f.latency_ns.p50, p.p50));
        }
    }
}

/// The performance goals that this run's cases can judge (on iceoryx2, for each law measured):
/// triggered/spin against lockstep/spin (p50 ≤ 1.3×, p99 ≤ 3×); triggered/hybrid against
/// triggered/spin (p50 ≤ 1.5×) with its controller under 20 % of a core; the controller's
/// compute in the loop (p99 ≤ 1 µs for `lqr` and `dlqr`, ≤ 2 µs for `fl`); lockstep flat out at
/// ≥ 0.9× the raw round trips per second.
pub fn goals(cases: &[CaseReport], floor: &Floor) -> Vec<Goal> {
    let find = |law: &str, sync: &str, wait: &str| {
        cases
            .iter()
            .find(|c| c.transport == "iceoryx2" && c.law == law && c.sync == sync && c.wait == wait)
            .and_then(|c| c.figures.as_ref())
    };
    let at_most = |what: String, value: Option<f64>, limit: f64| {
        value.map(|value| Goal {
            what,
            value,
            limit,
            at_least: false,
            met: value <= limit,
        })
    };
    let mut laws: Vec<&str> = Vec::new();
    for c in cases
        .iter()
        .filter(|c| c.transport == "iceoryx2" && c.law != "external")
    {
        if !laws.contains(&c.law.as_str()) {
            laws.push(&c.law);
        }
    }
    let mut out = Vec::new();
    for law in laws {
        let ts = find(law, "triggered", "spin");
        let ls = find(law, "lockstep", "spin");
        let th = find(law, "triggered", "hybrid");
        if let (Some(t), Some(l)) = (ts, ls) {
            out.extend(at_most(
                format!("{law}/triggered/spin p50 / {law}/lockstep/spin p50"),
                ratio(t.latency_ns.p50, l.latency_ns.p50),
                1.3,
            ));
            out.extend(at_most(
                format!("{law}/triggered/spin p99 / {law}/lockstep/spin p99"),
                ratio(t.latency_ns.p99, l.latency_ns.p99),
                3.0,
            ));
        }
        if let (Some(h), Some(t)) = (th, ts) {
            out.extend(at_most(
                format!("{law}/triggered/hybrid p50 / {law}/triggered/spin p50"),
                ratio(h.latency_ns.p50, t.latency_ns.p50),
                1.5,
            ));
        }
        if let Some(h) = th {
            out.extend(at_most(
                format!("{law}/triggered/hybrid controller CPU (share of a core)"),
                h.core_share("controller"),
                0.2,
            ));
        }
        let compute_limit = match law {
            "lqr" | "dlqr" => Some(1_000.0),
            "fl" => Some(2_000.0),
            _ => None,
        };
        if let Some(limit) = compute_limit {
            for c in cases
                .iter()
                .filter(|c| c.transport == "iceoryx2" && c.law == law)
            {
                if let Some(f) = &c.figures {
                    out.extend(at_most(
                        format!("{} compute p99 (ns)", c.name),
                        (f.compute_ns.count > 0).then_some(f.compute_ns.p99 as f64),
                        limit,
                    ));
                }
            }
        }
        if let Some(l) = ls
            && floor.round_trips_per_s > 0.0
        {
            let value = l.steps_per_s / floor.round_trips_per_s;
            out.push(Goal {
                what: format!("{law}/lockstep/spin steps/s / raw round trips/s"),
                value,
                limit: 0.9,
                at_least: true,
                met: value >= 0.9,
            });
        }
    }
    out
}

/// Baseline / iceoryx2 at p50 and p99 of the State → command latency, case by case (where both
/// were measured).
pub fn ratios(cases: &[CaseReport]) -> Vec<Ratio> {
    let mut out = Vec::new();
    for (b, bf) in cases
        .iter()
        .filter(|c| c.transport != "iceoryx2")
        .filter_map(|c| c.figures.as_ref().map(|f| (c, f)))
    {
        let twin = format!("{}/{}/{}/iceoryx2", b.law, b.sync, b.wait);
        if let Some(i) = cases
            .iter()
            .filter(|c| c.name == twin)
            .find_map(|c| c.figures.as_ref())
        {
            let r = |x: u64, y: u64| {
                if y == 0 {
                    f64::NAN
                } else {
                    x as f64 / y as f64
                }
            };
            out.push(Ratio {
                baseline: b.name.clone(),
                iceoryx2: twin,
                p50: r(bf.latency_ns.p50, i.latency_ns.p50),
                p99: r(bf.latency_ns.p99, i.latency_ns.p99),
            });
        }
    }
    out
}

/// A ratio to one decimal, or two below 1 (`0.04`, not `0.0`).
fn times(x: f64) -> String {
    if x < 1.0 {
        format!("{x:.2}")
    } else {
        format!("{x:.1}")
    }
}

fn row(s: &mut String, label: &str, h: &LatencySummary) {
    let us = |ns: u64| ns as f64 / 1e3;
    if h.count == 0 {
        let _ = writeln!(s, "  {label:<44} {:>9}", "-");
        return;
    }
    let _ = writeln!(
        s,
        "  {label:<44} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9}",
        us(h.p50),
        us(h.p90),
        us(h.p99),
        us(h.p999),
        us(h.p9999),
        us(h.max),
        h.mean / 1e3,
        h.count
    );
}

/// Which histogram of a case a section of the table shows.
type Pick = fn(&CaseFigures) -> &LatencySummary;

/// A failed case's row in a section: no figures.
fn failed_row(s: &mut String, label: &str) {
    let _ = writeln!(s, "  {label:<44} {:>9}", "FAILED");
}

/// The table on stdout.
pub fn table(r: &BenchReport) -> String {
    let mut s = String::new();
    let m = &r.machine;
    let st = &r.settings;
    let bridged = match st.bridge_cpus {
        Some((b, v)) => format!(" (bridge rows: bridge on CPU {b}, vehicle on CPU {v})"),
        None => String::new(),
    };
    let _ = writeln!(
        s,
        "hil bench: {} Hz, {} s per case, plant on CPU {}, controller on CPU {}{bridged}; {} \
         ({} cores), kernel {}, RT throttling {}, SCHED_FIFO {}",
        st.rate_hz,
        st.duration_s,
        st.cpus.0,
        st.cpus.1,
        m.cpu_model,
        m.cores,
        m.kernel,
        match m.sched_rt_runtime_us {
            Some(-1) => "off".to_owned(),
            Some(v) => format!("on ({v} µs/s)"),
            None => "unknown".to_owned(),
        },
        st.rt_priority.map_or("not asked".to_owned(), |p| format!(
            "{p} (not for spin cases)"
        ))
    );
    let header = format!(
        "  {:<44} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
        "µs", "p50", "p90", "p99", "p99.9", "p99.99", "max", "mean", "count"
    );
    let any_bridge = r.cases.iter().any(|c| c.transport == "bridge");
    let latency_title = if any_bridge {
        "State → command latency (plant: State published → command received; bridge rows: at \
         the vehicle, state sent on UDP → command received)"
    } else {
        "State → command latency (plant)"
    };
    let bridge_title = "bridge turnaround (vehicle state received → command sent: iceoryx2 + \
         controller + MAVLink codec)";
    let mut sections: Vec<(&str, Pick, bool)> = vec![
        (latency_title, |c| &c.latency_ns, false),
        (
            "controller compute (State read → command written)",
            |c| &c.compute_ns,
            false,
        ),
        (
            "controller wake-up lateness (free: after its deadline; triggered, lockstep: State \
             published → read)",
            |c| &c.wake_late_ns,
            false,
        ),
        ("controller period", |c| &c.period_ns, false),
        (
            "plant turn (receive, step the body or model, publish; lockstep: with the round trip)",
            |c| &c.plant_step_ns,
            false,
        ),
    ];
    if any_bridge {
        sections.insert(1, (bridge_title, |c| &c.bridge_latency_ns, true));
    }
    for (title, pick, bridge_only) in sections {
        let _ = writeln!(s, "\n{title}");
        s.push_str(&header);
        for c in r
            .cases
            .iter()
            .filter(|c| !bridge_only || c.transport == "bridge")
        {
            match &c.figures {
                Some(f) => row(&mut s, &c.name, pick(f)),
                None => failed_row(&mut s, &c.name),
            }
        }
        match title {
            t if t.starts_with("State") => {
                row(
                    &mut s,
                    "floor: raw iceoryx2 round trip",
                    &r.floor.round_trip_ns,
                );
                for (key, h) in &r.floor.paced_round_trip_ns {
                    row(&mut s, &format!("floor: paced {key}"), h);
                }
            }
            t if t.contains("lateness") => row(
                &mut s,
                "floor: bare timer loop (sleep)",
                &r.floor.timer_loop_wake_late_ns,
            ),
            _ => {}
        }
    }
    let _ = writeln!(s, "\ncounts");
    let _ = writeln!(
        s,
        "  {:<44} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>11}",
        "",
        "steps",
        "overruns",
        "plant ov",
        "dropped",
        "stale",
        "rejected",
        "failsafe",
        "allocations"
    );
    for c in &r.cases {
        let a = |v: Option<u64>| v.map_or("-".to_owned(), |n| n.to_string());
        let Some(f) = &c.figures else {
            failed_row(&mut s, &c.name);
            continue;
        };
        let _ = writeln!(
            s,
            "  {:<44} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>11}",
            c.name,
            f.steps,
            f.overruns,
            f.plant_overruns,
            f.dropped_samples,
            f.stale_samples,
            f.rejected_samples,
            f.failsafe_entries,
            format!(
                "{} / {}",
                a(f.loop_allocations[0]),
                a(f.loop_allocations[1])
            )
        );
    }
    if !r.ratios.is_empty() {
        let _ = writeln!(
            s,
            "\nbaseline / iceoryx2, State → command latency (bridge: the vehicle's round trip / \
             the iceoryx2 plant's)"
        );
        for x in &r.ratios {
            let _ = writeln!(
                s,
                "  {:<44} p50 {:>6}×   p99 {:>6}×",
                x.baseline,
                times(x.p50),
                times(x.p99)
            );
        }
    }
    let rt = r.floor.round_trip_ns;
    if rt.count > 0 {
        let _ = writeln!(
            s,
            "\nagainst the floor (raw iceoryx2 round trip: {:.0} per second flat out), and what \
             each process cost",
            r.floor.round_trips_per_s
        );
        let _ = writeln!(
            s,
            "  {:<44} {:>9} {:>9} {:>9} {:>12} {:>11} {:>10}",
            "", "p50/flat", "p99/flat", "p50/paced", "steps/s", "plant core", "ctrl core"
        );
        let pct = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{:.1} %", 100.0 * x));
        for c in r.cases.iter() {
            let Some(f) = &c.figures else { continue };
            let plant = if f.cpu_ns.contains_key("plant") {
                "plant"
            } else {
                "vehicle"
            };
            let _ = writeln!(
                s,
                "  {:<44} {:>8.2}× {:>8.2}× {:>9} {:>12.0} {:>11} {:>10}",
                c.name,
                f.latency_ns.p50 as f64 / rt.p50.max(1) as f64,
                f.latency_ns.p99 as f64 / rt.p99.max(1) as f64,
                f.vs_paced_floor_p50
                    .map_or("-".to_owned(), |x| format!("{}×", times(x))),
                f.steps_per_s,
                pct(f.core_share(plant)),
                pct(f.core_share("controller")),
            );
        }
    }
    if !r.goals.is_empty() {
        let _ = writeln!(s, "\ngoals (this run's own figures)");
        for g in &r.goals {
            let _ = writeln!(
                s,
                "  {:<64} {:>10.3} {} {:<8} {}",
                g.what,
                g.value,
                if g.at_least { ">=" } else { "<=" },
                g.limit,
                if g.met { "met" } else { "NOT met" }
            );
        }
    }
    // One line per program: the law names it in the rows.
    let external: std::collections::BTreeMap<&str, &str> = r
        .cases
        .iter()
        .filter_map(|c| {
            let who = c.name.split('/').next().unwrap_or("");
            c.controller_cmd.as_deref().map(|cmd| (who, cmd))
        })
        .collect();
    if !external.is_empty() {
        let _ = writeln!(
            s,
            "\nexternal controllers (compute: the compute_ns of their commands)"
        );
        for (law, cmd) in external {
            let _ = writeln!(s, "  {law:<44} {cmd}");
        }
    }
    let failed: Vec<&CaseReport> = r.failed().collect();
    if !failed.is_empty() {
        let _ = writeln!(
            s,
            "
failed: {} of {} cases (no figures; the others were measured)",
            failed.len(),
            r.cases.len()
        );
        for c in failed {
            let _ = writeln!(s, "  {:<44} {}", c.name, c.error.as_deref().unwrap_or(""));
        }
    }
    s
}
