//! `hil clean`: the resources of a domain's dead nodes go, a live run's stay.

use std::time::Duration;

use serde_json::Value;

mod common;
use common::*;

fn clean(d: &Domain) -> Value {
    json_of(&d.hil("clean", &["--json"]).output().unwrap(), "hil clean")
}

fn names(v: &Value, key: &str) -> Vec<String> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("no {key} in {v}"))
        .iter()
        .map(|n| n["name"].as_str().unwrap().to_owned())
        .collect()
}

/// A plant of `d` waiting for its controller (for up to 60 s), once it has said so.
fn waiting_plant(d: &Domain, extra: &[&str]) -> (std::process::Child, SharedText) {
    let mut args = vec!["--sync", "free", "--duration", "1", "--json"];
    args.extend(["--peer-timeout", "60"]);
    args.extend(extra);
    let mut plant = d.spawn("plant", &args);
    let err = watch(&mut plant);
    assert!(
        wait_for_text(&err, "waiting for the controller", Duration::from_secs(60)),
        "the plant never waited: {}",
        err.lock().unwrap()
    );
    (plant, err)
}

type SharedText = std::sync::Arc<std::sync::Mutex<String>>;

#[test]
fn clean_removes_what_a_killed_plant_left_and_reports_the_dead_node() {
    let d = Domain::new();
    let (mut plant, _) = waiting_plant(&d, &[]);
    kill9(&mut plant);
    let left = d.leftovers();
    assert!(
        left.iter().any(|f| f.ends_with(".event")),
        "a killed plant leaves its listener's socket: {left:?}"
    );
    let v = clean(&d);
    assert_eq!(names(&v, "dead_nodes"), ["hil-plant-default"], "{v}");
    assert_eq!(v["dead_nodes"][0]["pid"], plant.id(), "{v}");
    assert_eq!(v["dead_nodes"][0]["removed"], true, "{v}");
    assert_eq!(v["removed"], 1, "{v}");
    assert!(names(&v, "alive_nodes").is_empty(), "{v}");
    assert_eq!(v["domain_segment_removed"], true, "{v}");
    assert_eq!(v["files_before"], left.len(), "{v}");
    assert_eq!(v["files_after"], 0, "{v}");
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
    // Nothing is left to do the second time.
    let again = clean(&d);
    assert_eq!(again["removed"], 0, "{again}");
    assert_eq!(again["files_before"], 0, "{again}");
}

#[test]
fn clean_during_a_live_run_removes_nothing_of_it_and_the_run_flies_on() {
    let d = Domain::new();
    let (plant, _) = waiting_plant(&d, &[]);
    let before = d.leftovers();
    let v = clean(&d);
    assert_eq!(names(&v, "alive_nodes"), ["hil-plant-default"], "{v}");
    assert!(names(&v, "dead_nodes").is_empty(), "{v}");
    assert_eq!(v["removed"], 0, "{v}");
    assert_eq!(v["domain_segment_removed"], false, "{v}");
    assert_eq!(
        d.leftovers(),
        before,
        "hil clean touched a live node's files"
    );
    // The controller comes, the run flies; cleaning meanwhile touches neither.
    let ctl = d.spawn(
        "controller",
        &["--sync", "free", "--duration", "1", "--json"],
    );
    let during = clean(&d);
    assert!(names(&during, "dead_nodes").is_empty(), "{during}");
    assert_eq!(during["removed"], 0, "{during}");
    let p = json_of(&plant.wait_with_output().unwrap(), "hil plant");
    json_of(&ctl.wait_with_output().unwrap(), "hil controller");
    assert_eq!(p["stable"], true, "{p}");
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}

#[test]
fn clean_of_another_domain_leaves_a_killed_plants_files_alone() {
    let (d, other) = (Domain::new(), Domain::new());
    let (mut plant, _) = waiting_plant(&d, &[]);
    kill9(&mut plant);
    let left = d.leftovers();
    // The other domain's prefix in the same folder: nothing of `d` is its.
    let root = format!("{}/", d.root_path().display());
    let o = std::process::Command::new(HIL)
        .args(["clean", "--json", "--iox2-prefix", other.prefix()])
        .args(["--iox2-root", &root])
        .output()
        .unwrap();
    let v = json_of(&o, "hil clean");
    assert!(names(&v, "dead_nodes").is_empty(), "{v}");
    assert_eq!(d.leftovers(), left);
    assert_eq!(clean(&d)["removed"], 1);
    assert!(d.leftovers().is_empty(), "left behind: {:?}", d.leftovers());
}
