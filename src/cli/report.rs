//! The JSON the processes print, and the loop-figures table every flying subcommand shows.

use std::fmt::Write as _;

use hil_controller::node::ControllerReport;
use hil_plant::node::PlantReport;
use hil_record::report::ProcessFigures;
use serde_json::{Value, json};

/// `hil plant --json`: the flight summary of `hil sim` plus `processes.plant`.
pub fn plant_json(r: &PlantReport) -> Value {
    let mut v = serde_json::to_value(&r.summary).unwrap_or_else(|_| json!({}));
    v["sync"] = json!(r.process.sync);
    v["log_rows"] = json!(r.log_rows);
    v["processes"] = json!({ "plant": figures(&r.process) });
    v
}

/// `hil controller --json`: the law and `processes.controller`.
pub fn controller_json(law: &str, r: &ControllerReport) -> Value {
    json!({
        "law": law,
        "sync": r.process.sync,
        "last_sim_time_s": r.last_sim_time,
        "log_rows": r.log_rows,
        "processes": { "controller": figures(&r.process) },
    })
}

pub fn figures(p: &ProcessFigures) -> Value {
    serde_json::to_value(p).unwrap_or_else(|_| json!({}))
}

fn us(v: &Value, key: &str, pct: &str) -> String {
    match v.get(key).and_then(|h| h.get(pct)).and_then(Value::as_f64) {
        Some(ns) if v[key]["count"].as_u64().unwrap_or(0) > 0 => format!("{:.1}", ns / 1e3),
        _ => "-".into(),
    }
}

fn count(v: &Value, key: &str) -> String {
    v.get(key).map_or("-".into(), |x| match x {
        Value::Number(n) => n.to_string(),
        Value::Null => "-".into(),
        other => other.to_string(),
    })
}

/// One column per process: steps, overruns, the latency histograms (µs), the counters.
pub fn loop_table(procs: &[(&str, &ProcessFigures)]) -> String {
    let values: Vec<(&str, Value)> = procs.iter().map(|(n, p)| (*n, figures(p))).collect();
    loop_table_json(&values)
}

pub fn loop_table_json(procs: &[(&str, Value)]) -> String {
    let mut s = String::new();
    let _ = write!(s, "\n{:<38}", "loop figures (µs: p50 / p99 / max)");
    for (name, _) in procs {
        let _ = write!(s, " | {name:>26}");
    }
    let _ = writeln!(s);
    let hist = |key: &str| -> Vec<String> {
        procs
            .iter()
            .map(|(_, v)| {
                format!(
                    "{} / {} / {}",
                    us(v, key, "p50"),
                    us(v, key, "p99"),
                    us(v, key, "max")
                )
            })
            .collect()
    };
    let counts = |key: &str| -> Vec<String> { procs.iter().map(|(_, v)| count(v, key)).collect() };
    let mut rows: Vec<(&str, Vec<String>)> = vec![
        ("pid", counts("pid")),
        (
            "sync / wait",
            procs
                .iter()
                .map(|(_, v)| {
                    format!(
                        "{} / {}",
                        v["sync"].as_str().unwrap_or("?"),
                        v["wait"].as_str().unwrap_or("?")
                    )
                })
                .collect(),
        ),
        ("steps", counts("steps")),
        ("overruns", counts("overruns")),
        ("wake-up lateness", hist("wake_late_ns")),
        ("period", hist("period_ns")),
        ("step time", hist("step_ns")),
        ("compute", hist("compute_ns")),
        ("State → command latency", hist("latency_ns")),
        ("gap between fresh samples", hist("gap_ns")),
        (
            "late (held): commands / states",
            procs
                .iter()
                .map(|(_, v)| {
                    let late = if v.get("late_commands").is_some() {
                        count(v, "late_commands")
                    } else {
                        count(v, "late_states")
                    };
                    let of = if v.get("late_commands").is_some() {
                        "commands"
                    } else {
                        "states"
                    };
                    format!("{late} {of}")
                })
                .collect(),
        ),
        (
            "longest gap / lost after (ms)",
            procs
                .iter()
                .map(|(_, v)| {
                    let ms = |k: &str| {
                        v[k].as_f64()
                            .map_or("-".into(), |ns| format!("{:.1}", ns / 1e6))
                    };
                    format!("{} / {}", ms("longest_gap_ns"), ms("lost_timeout_ns"))
                })
                .collect(),
        ),
        ("stale commands", counts("stale_commands")),
        ("stale states", counts("stale_states")),
        ("rejected samples", counts("rejected_samples")),
        ("dropped samples", counts("dropped_samples")),
        (
            "failsafe entries / exits",
            procs
                .iter()
                .map(|(_, v)| {
                    format!(
                        "{} / {}",
                        count(v, "failsafe_entries"),
                        count(v, "failsafe_exits")
                    )
                })
                .collect(),
        ),
        ("plant lost", counts("peer_lost")),
        (
            "events (kind: count)",
            procs
                .iter()
                .map(|(_, v)| {
                    let e: Vec<String> = v["events"]
                        .as_object()
                        .map(|m| m.iter().map(|(k, n)| format!("{k}: {n}")).collect())
                        .unwrap_or_default();
                    if e.is_empty() {
                        "none".into()
                    } else {
                        e.join(", ")
                    }
                })
                .collect(),
        ),
        (
            "loop allocations (ours / iceoryx2)",
            procs
                .iter()
                .map(|(_, v)| {
                    format!(
                        "{} / {}",
                        count(v, "loop_allocations"),
                        count(v, "ipc_allocations")
                    )
                })
                .collect(),
        ),
        (
            "context switches (vol. / invol.)",
            procs
                .iter()
                .map(|(_, v)| {
                    format!(
                        "{} / {}",
                        v["context_switches"][0], v["context_switches"][1]
                    )
                })
                .collect(),
        ),
        (
            "ended",
            procs
                .iter()
                .map(|(_, v)| v["ended"].as_str().unwrap_or("?").to_owned())
                .collect(),
        ),
    ];
    // The recording, where a process has one (`--mcap`, `--foxglove`): before `ended`.
    let recorded = |f: &dyn Fn(&Value) -> Option<String>| -> Vec<String> {
        procs
            .iter()
            .map(|(_, v)| f(&v["recording"]).unwrap_or_else(|| "-".into()))
            .collect()
    };
    if procs
        .iter()
        .any(|(_, v)| v["recording"]["mcap"].is_object())
    {
        let cells = recorded(&|r| {
            let m = r.get("mcap")?;
            Some(format!(
                "{} / {:.1}",
                m["messages"],
                m["bytes"].as_f64()? / 1e6
            ))
        });
        rows.insert(rows.len() - 1, ("MCAP messages / MB", cells));
    }
    if procs
        .iter()
        .any(|(_, v)| v["recording"]["live"].is_object())
    {
        let cells = recorded(&|r| {
            let l = r.get("live")?;
            Some(format!(
                "{} / {} / {}",
                l["clients"], l["sent"], l["dropped"]
            ))
        });
        rows.insert(
            rows.len() - 1,
            ("live view: clients / sent / dropped", cells),
        );
    }
    for (label, cells) in rows {
        let _ = write!(s, "  {label:<36}");
        for c in cells {
            let _ = write!(s, " | {c:>26}");
        }
        let _ = writeln!(s);
    }
    s
}
