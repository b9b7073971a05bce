//! `hil bench`: the latency and jitter of every controller step, with the plant pinned to one
//! core and the controller to the other, as two processes of the real binary, for every case of
//! a matrix (laws × sync modes × wait strategies), side by side in one run with the same loops
//! over UDP and Unix datagram sockets and with the floor (the raw iceoryx2 round trip and a bare
//! timer loop). With `--bridge`, also the round trip through the bridge: `hil bridge` and
//! `hil vehicle` in the plant's place, MAVLink over UDP between them, next to the lockstep loop
//! on iceoryx2 alone.
//!
//! Every figure is a percentile over many steps, read from hdrhistograms with nanosecond
//! resolution; no single timing is reported.

pub mod case;
pub mod error;
pub mod floor;
pub mod hgrm;
pub mod machine;
pub mod netns;
pub mod percentile_plot;
pub mod report;
pub mod runner;

use std::collections::BTreeMap;
use std::path::Path;

use hdrhistogram::Histogram;

use case::Case;
pub use error::BenchError;
pub use floor::paced_key;
use report::{BenchReport, CaseReport, Floor, Settings};
use runner::{CaseResult, RunOptions};

/// What a benchmark runs.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub run: RunOptions,
    pub cases: Vec<Case>,
    /// Round trips of the raw iceoryx2 floor.
    pub floor_round_trips: u64,
}

/// Everything measured, with the whole histograms for the `.hgrm` files and the plot.
pub struct Bench {
    /// Every case, the failed ones with their error.
    pub report: BenchReport,
    /// The cases that were measured.
    pub results: Vec<CaseResult>,
    pub floor_round_trip: Histogram<u64>,
    /// The paced floors by `RATE/WAIT` (`1000/hybrid`).
    pub floor_paced: BTreeMap<String, Histogram<u64>>,
    pub floor_timer: Histogram<u64>,
}

/// The waits of the paced cases (free and triggered), each once, in the order first met: the
/// paced floors to measure.
fn paced_waits(cases: &[Case]) -> Vec<String> {
    let mut waits: Vec<String> = Vec::new();
    for c in cases.iter().filter(|c| c.sync != "lockstep") {
        if !waits.contains(&c.wait) {
            waits.push(c.wait.clone());
        }
    }
    waits
}

/// Runs the floor, then every case; `progress(done, total, what)` after each step. A case that
/// fails is reported with its error (see [`BenchReport::failed`]) and the next one runs: one
/// stuck port or crashed peer does not cost the rest of a long run. Only the floor, which runs
/// first, ends the benchmark with an error.
pub fn run(
    opts: &BenchOptions,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Bench, BenchError> {
    let waits = paced_waits(&opts.cases);
    let total = opts.cases.len() + 2 + waits.len();
    let r = &opts.run;
    progress(0, total, "floor: raw iceoryx2 round trip");
    let flat = floor::iceoryx2_round_trip(&r.ipc, r.cpus, opts.floor_round_trips)?;
    let mut floor_paced = BTreeMap::new();
    let period_ns = (1e9 / r.rate_hz).round() as u64;
    for (i, wait) in waits.iter().enumerate() {
        let key = paced_key(r.rate_hz, wait);
        progress(1 + i, total, &format!("floor: paced round trip {key}"));
        let pace = floor::Pace {
            period_ns,
            wait: wait
                .parse()
                .map_err(|e| BenchError::Floor(format!("wait `{wait}`: {e}")))?,
            round_trips: ((r.duration_s * r.rate_hz) as u64).max(100),
        };
        floor_paced.insert(key, floor::iceoryx2_paced_round_trip(&r.ipc, r.cpus, pace)?);
    }
    let done = 1 + waits.len();
    progress(done, total, "floor: bare timer loop");
    let floor_timer = floor::timer_loop(r.cpus.1, r.rate_hz, r.duration_s, r.rt_priority);
    let mut results = Vec::with_capacity(opts.cases.len());
    let mut cases = Vec::with_capacity(opts.cases.len());
    for (i, case) in opts.cases.iter().enumerate() {
        progress(done + 1 + i, total, &case.name());
        match runner::run_case(r, case, i) {
            Ok(result) => {
                cases.push(CaseReport::new(&result));
                results.push(result);
            }
            Err(e) => {
                tracing::warn!("bench: {e}");
                cases.push(CaseReport::failed(case, e.in_case()));
            }
        }
    }
    progress(total, total, "done");
    let granted =
        results
            .iter()
            .find(|r| r.bridge.is_none())
            .map_or(serde_json::Value::Null, |f| {
                serde_json::json!({
                    "plant": f.plant["processes"]["plant"]["rt"],
                    "controller": f.controller["processes"]["controller"]["rt"],
                })
            });
    let floor = Floor {
        round_trip_ns: report::summary(Some(&flat.hist)),
        round_trips_per_s: flat.per_s,
        paced_round_trip_ns: floor_paced
            .iter()
            .map(|(k, h)| (k.clone(), report::summary(Some(h))))
            .collect(),
        timer_loop_wake_late_ns: report::summary(Some(&floor_timer)),
    };
    report::against_floor(&mut cases, &floor, r.rate_hz);
    let report = BenchReport {
        machine: machine::Machine::describe(),
        settings: Settings {
            rate_hz: r.rate_hz,
            duration_s: r.duration_s,
            cpus: r.cpus,
            bridge_cpus: opts
                .cases
                .iter()
                .any(|c| c.transport == "bridge")
                .then_some(r.bridge_cpus),
            rt_priority: r.rt_priority,
            cpu_dma_latency: r.cpu_dma_latency,
            granted,
        },
        ratios: report::ratios(&cases),
        goals: report::goals(&cases, &floor),
        cases,
        floor,
    };
    Ok(Bench {
        report,
        results,
        floor_round_trip: flat.hist,
        floor_paced,
        floor_timer,
    })
}

impl Bench {
    /// Every histogram by file stem: `<case>--<metric>` and `floor--<what>`.
    pub fn histograms(&self) -> BTreeMap<String, &Histogram<u64>> {
        let mut m = BTreeMap::new();
        for r in &self.results {
            for (name, h) in &r.hist {
                m.insert(format!("{}--{}", r.case.name().replace('/', "_"), name), h);
            }
        }
        m.insert("floor--round_trip_ns".into(), &self.floor_round_trip);
        for (key, h) in &self.floor_paced {
            m.insert(
                format!("floor--paced_round_trip_ns--{}", key.replace('/', "_")),
                h,
            );
        }
        m.insert("floor--timer_loop_wake_late_ns".into(), &self.floor_timer);
        m
    }

    /// One `.hgrm` percentile distribution (µs) per histogram into `dir`.
    pub fn write_hgrm(&self, dir: &Path) -> Result<usize, BenchError> {
        let err = |path: &Path, source| BenchError::Write {
            path: path.to_owned(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(|e| err(dir, e))?;
        let all = self.histograms();
        for (stem, h) in &all {
            let path = dir.join(format!("{stem}.hgrm"));
            hgrm::write_hgrm(h, &path, 1000.0).map_err(|e| err(&path, e))?;
        }
        Ok(all.len())
    }

    /// State → command latency against percentile, one line per case, and the floor.
    pub fn plot(&self, out: &Path) -> Result<(), BenchError> {
        let mut series: Vec<percentile_plot::Series<'_>> = self
            .results
            .iter()
            .filter_map(|r| {
                r.hist.get("latency_ns").map(|h| percentile_plot::Series {
                    label: r.case.name(),
                    hist: h,
                })
            })
            .collect();
        series.push(percentile_plot::Series {
            label: "floor: raw iceoryx2 round trip".into(),
            hist: &self.floor_round_trip,
        });
        for (key, h) in &self.floor_paced {
            series.push(percentile_plot::Series {
                label: format!("floor: paced {key}"),
                hist: h,
            });
        }
        let m = &self.report.machine;
        let title = format!(
            "State → command latency, {} Hz, plant on CPU {}, controller on CPU {} ({}, {} cores)",
            self.report.settings.rate_hz,
            self.report.settings.cpus.0,
            self.report.settings.cpus.1,
            m.cpu_model,
            m.cores
        );
        percentile_plot::plot_percentiles(&series, &title, out).map_err(|e| BenchError::Plot {
            path: out.to_owned(),
            message: e.to_string(),
        })
    }
}
