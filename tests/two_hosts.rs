//! The plant and the controller on two hosts, through Zenoh (`--transport zenoh`, the cargo
//! feature `zenoh`). Two hosts on one machine: two network namespaces joined by a veth pair,
//! each process with its own empty tmpfs on /dev/shm and on the iceoryx2 folder (a network
//! namespace isolates neither), TCP between the two addresses. These need root, as CI runs;
//! without it they fail and say so. The loopback ones (`hil run --transport zenoh`, garbage from
//! a third peer, a restarted controller) need nothing.
//!
//! Every test has its own namespaces, addresses, ports and iceoryx2 domain, so they run in
//! parallel.

mod common;
use common::*;

#[cfg(not(feature = "zenoh"))]
#[test]
fn transport_zenoh_in_a_build_without_the_feature_is_refused_naming_the_build() {
    let d = Domain::new();
    for sub in ["run", "plant", "controller"] {
        let o = d.hil(sub, &["--transport", "zenoh"]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{sub}: {err}");
        assert!(err.contains("--features zenoh"), "{sub}: {err}");
    }
}

#[cfg(feature = "zenoh")]
mod with_zenoh {
    use std::path::Path;
    use std::process::{Child, Command, Stdio};
    use std::time::Duration;

    use super::*;
    use hil_bench::netns::{Host, HostPair};
    use zenoh::Wait;

    /// Two hosts, or the reason they cannot be had (the test fails with it).
    fn hosts() -> HostPair {
        HostPair::new().unwrap_or_else(|e| panic!("tests/two_hosts.rs needs two hosts: {e}"))
    }

    /// `hil SUB ARGS` on `host`, in domain `d`, behind its own tmpfs mounts.
    fn spawn_on(host: &Host, d: &Domain, sub: &str, args: &[&str]) -> Child {
        let mut all: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        all.extend(d.args());
        let mut argv: Vec<&str> = vec![sub];
        argv.extend(all.iter().map(String::as_str));
        spawn_argv_on(host, d, &argv)
    }

    /// `hil ARGV` on `host`, behind the tmpfs mounts under `d`'s folder, without the domain's
    /// options (for a process that speaks no iceoryx2).
    fn spawn_argv_on(host: &Host, d: &Domain, argv: &[&str]) -> Child {
        let root = d.root_path().display().to_string();
        let (program, wrapped) = host.command(&root, HIL, argv);
        Command::new(program)
            .args(wrapped)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }

    #[test]
    fn lockstep_over_zenoh_on_one_host_equals_sim_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let flight = ["--law", "fl", "--duration", "3", "--control-rate", "250"];
        let expect = sim_log(dir.path(), "sim.csv", &flight);
        let got = dir.path().join("run.csv");
        let at = format!("tcp/127.0.0.1:{}", free_tcp_port());
        let d = Domain::new();
        let mut args = flight.to_vec();
        args.extend(["--sync", "lockstep", "--transport", "zenoh"]);
        args.extend(["--zenoh-listen", &at, "--out", got.to_str().unwrap()]);
        args.push("--json");
        let v = json_of(
            &d.hil("run", &args).output().unwrap(),
            "hil run --transport zenoh",
        );
        assert_same_file(&got, &expect);
        for role in ["plant", "controller"] {
            assert_eq!(v["processes"][role]["transport"], "zenoh", "{role}");
            assert_eq!(v["processes"][role]["rejected_samples"], 0, "{role}");
        }
        assert_eq!(v["processes"]["plant"]["ended"], "completed");
        assert_eq!(v["processes"]["controller"]["steps"], 751);
    }

    #[test]
    fn lockstep_between_two_hosts_equals_sim_bit_for_bit() {
        let pair = hosts();
        let dir = tempfile::tempdir().unwrap();
        let flight = ["--law", "lqr", "--duration", "3"];
        let expect = sim_log(dir.path(), "sim.csv", &flight);
        let got = dir.path().join("plant.csv");
        let d = Domain::new();
        let listen = format!("tcp/{}:7447", pair.a.addr);
        let mut p = flight.to_vec();
        p.extend(["--sync", "lockstep", "--transport", "zenoh"]);
        p.extend(["--zenoh-listen", &listen, "--out", got.to_str().unwrap()]);
        p.push("--json");
        let mut c = flight.to_vec();
        c.extend(["--sync", "lockstep", "--transport", "zenoh"]);
        c.extend(["--zenoh-connect", &listen, "--json"]);
        // The controller first: it waits for the plant and connects once it listens.
        let ctl = spawn_on(&pair.b, &d, "controller", &c);
        let plant = spawn_on(&pair.a, &d, "plant", &p);
        let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant on host A");
        let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller on host B");
        assert_same_file(&got, &expect);
        assert_eq!(pv["processes"]["plant"]["transport"], "zenoh");
        assert_eq!(cv["processes"]["controller"]["steps"], 3001);
        // Nothing of iceoryx2 on this host's own /dev/shm or folder: it all went by TCP.
        assert!(d.leftovers().is_empty(), "{:?}", d.leftovers());
    }

    #[test]
    fn iceoryx2_does_not_cross_the_two_hosts_so_no_test_passes_through_shared_memory() {
        let pair = hosts();
        let d = Domain::new();
        let args = ["--sync", "free", "--duration", "2", "--peer-timeout", "1"];
        let ctl = spawn_on(&pair.b, &d, "controller", &args);
        let plant = spawn_on(&pair.a, &d, "plant", &args);
        for (what, child) in [("plant", plant), ("controller", ctl)] {
            let o = child.wait_with_output().unwrap();
            assert!(
                !o.status.success(),
                "the {what} found its peer over iceoryx2 across the two hosts: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
    }

    /// A free flight between the two hosts: the plant's and the controller's reports, and the
    /// plant's events; `during` runs while they fly (after the plant armed).
    fn free_flight(
        duration: &str,
        during: impl FnOnce(&HostPair, &Events),
    ) -> (serde_json::Value, serde_json::Value, Events) {
        let pair = hosts();
        let d = Domain::new();
        let listen = format!("tcp/{}:7447", pair.a.addr);
        let ev = Events::new();
        let eva = ev.args();
        let mut p = vec![
            "--sync",
            "free",
            "--duration",
            duration,
            "--transport",
            "zenoh",
        ];
        p.extend(["--zenoh-listen", &listen, "--json", &eva[0], &eva[1]]);
        let mut c = vec![
            "--sync",
            "free",
            "--duration",
            duration,
            "--transport",
            "zenoh",
        ];
        c.extend(["--zenoh-connect", &listen, "--json"]);
        let plant = spawn_on(&pair.a, &d, "plant", &p);
        let ctl = spawn_on(&pair.b, &d, "controller", &c);
        assert!(
            ev.wait_for("armed", Duration::from_secs(30)),
            "{}",
            ev.dump()
        );
        during(&pair, &ev);
        let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant on host A");
        let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller on host B");
        (pv, cv, ev)
    }

    #[test]
    fn a_free_flight_between_two_hosts_is_stable_and_follows_the_paper() {
        // The paper's 30 s: its reference comes to rest in time for the last 5 s to settle.
        let (pv, cv, _) = free_flight("30", |_, _| {});
        assert_eq!(pv["stable"], true, "{pv}");
        assert!(
            pv["final_position_error_m"].as_f64().unwrap() < 0.05,
            "{pv}"
        );
        let plant = &pv["processes"]["plant"];
        assert_eq!(plant["transport"], "zenoh");
        assert_eq!(plant["ended"], "completed");
        assert_eq!(plant["rejected_samples"], 0);
        assert!(
            plant["latency_ns"]["count"].as_u64().unwrap() > 5_000,
            "{plant}"
        );
        assert_eq!(cv["processes"]["controller"]["transport"], "zenoh");
    }

    #[test]
    fn the_link_down_for_half_a_second_enters_failsafe_and_leaves_it() {
        let (pv, _, ev) = free_flight("8", |pair, _| {
            std::thread::sleep(Duration::from_secs(2));
            pair.a.ip(&["link", "set", &pair.a.veth, "down"]).unwrap();
            std::thread::sleep(Duration::from_millis(500));
            pair.a.ip(&["link", "set", &pair.a.veth, "up"]).unwrap();
        });
        let plant = &pv["processes"]["plant"];
        let entries = plant["failsafe_entries"].as_u64().unwrap();
        assert!(entries >= 1, "no failsafe for a link down 0.5 s: {plant}");
        assert_eq!(plant["failsafe_exits"], entries, "{plant}");
        assert_eq!(
            ev.count("failsafe_entered") as u64,
            entries,
            "{}",
            ev.dump()
        );
        assert_eq!(ev.count("failsafe_left") as u64, entries, "{}", ev.dump());
        assert_eq!(plant["ended"], "completed", "{plant}");
        // Held at hover for about half a second: it stays near its track (the flight is too
        // short to settle, so `stable` says nothing here).
        assert!(pv["diverged_at_s"].is_null(), "{pv}");
        assert!(pv["max_position_error_m"].as_f64().unwrap() < 0.5, "{pv}");
    }

    /// A third peer on the plant's endpoint, publishing `frames` on `key` until `stop`.
    fn rogue(at: &str, key: &str, frames: Vec<Vec<u8>>, stop: &std::sync::atomic::AtomicBool) {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("connect/endpoints", &format!("[\"{at}\"]"))
            .unwrap();
        c.insert_json5("listen/endpoints", "[]").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        let s = zenoh::open(c).wait().unwrap();
        let p = s.declare_publisher(key.to_owned()).wait().unwrap();
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            for f in &frames {
                p.put(f.clone()).wait().unwrap();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        s.close().wait().unwrap();
    }

    #[test]
    fn garbage_from_a_third_peer_on_the_key_expression_is_refused_and_counted() {
        let d = Domain::new();
        let at = format!("tcp/127.0.0.1:{}", free_tcp_port());
        let run_id = format!("garbage{}", std::process::id());
        let ev = Events::new();
        let eva = ev.args();
        let common = ["--run-id", &run_id, "--sync", "free", "--duration", "4"];
        let mut p = common.to_vec();
        p.extend(["--transport", "zenoh", "--zenoh-listen", &at, "--json"]);
        p.extend([eva[0].as_str(), eva[1].as_str()]);
        let mut c = common.to_vec();
        c.extend(["--transport", "zenoh", "--zenoh-connect", &at, "--json"]);
        let plant = d.spawn("plant", &p);
        let ctl = d.spawn("controller", &c);
        assert!(
            ev.wait_for("armed", Duration::from_secs(30)),
            "{}",
            ev.dump()
        );
        // Not a frame; our magic with another contract version; a frame of the wrong size.
        let mut other_version = b"HILZ".to_vec();
        other_version.extend(2u32.to_le_bytes());
        other_version.extend(104u32.to_le_bytes());
        other_version.extend([0u8; 104]);
        let mut short = b"HILZ".to_vec();
        short.extend(1u32.to_le_bytes());
        short.extend(8u32.to_le_bytes());
        short.extend([0u8; 8]);
        let frames = vec![b"garbage".to_vec(), other_version, short];
        let stop = std::sync::atomic::AtomicBool::new(false);
        let key = format!("hil/{run_id}/rotor_cmd");
        std::thread::scope(|s| {
            s.spawn(|| rogue(&at, &key, frames, &stop));
            std::thread::sleep(Duration::from_millis(1500));
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
        });
        let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant");
        let _ = json_of(&ctl.wait_with_output().unwrap(), "hil controller");
        let plant = &pv["processes"]["plant"];
        let rejected = plant["rejected_samples"].as_u64().unwrap();
        assert!(rejected >= 3, "the garbage was not refused: {plant}");
        let told = ev.named("rejected");
        assert!(!told.is_empty(), "{}", ev.dump());
        assert_eq!(plant["ended"], "completed", "{plant}");
        assert!(pv["diverged_at_s"].is_null(), "{pv}");
        assert!(
            pv["max_position_error_m"].as_f64().unwrap() < 0.2,
            "garbage moved the body: {pv}"
        );
        assert_eq!(plant["failsafe_entries"], 0, "{plant}");
    }

    #[test]
    fn a_restarted_controller_is_found_again_over_zenoh() {
        let d = Domain::new();
        let at = format!("tcp/127.0.0.1:{}", free_tcp_port());
        let ev = Events::new();
        let eva = ev.args();
        let mut p = vec!["--sync", "free", "--duration", "8", "--transport", "zenoh"];
        p.extend(["--zenoh-listen", &at, "--json", &eva[0], &eva[1]]);
        let c = [
            "--sync",
            "free",
            "--duration",
            "8",
            "--transport",
            "zenoh",
            "--zenoh-connect",
            &at,
            "--json",
        ];
        let plant = d.spawn("plant", &p);
        let mut ctl = d.spawn("controller", &c);
        assert!(
            ev.wait_for("armed", Duration::from_secs(30)),
            "{}",
            ev.dump()
        );
        std::thread::sleep(Duration::from_secs(1));
        let killed_ns = hil_loop::clock::monotonic_ns();
        kill9(&mut ctl);
        assert!(
            ev.wait_for("failsafe_entered", Duration::from_secs(5)),
            "{}",
            ev.dump()
        );
        let ctl = d.spawn("controller", &c);
        assert!(
            ev.wait_for("peer_restarted", Duration::from_secs(20)),
            "{}",
            ev.dump()
        );
        let pv = json_of(&plant.wait_with_output().unwrap(), "hil plant");
        let _ = ctl.wait_with_output().unwrap();
        let plant = &pv["processes"]["plant"];
        assert_eq!(plant["ended"], "completed", "{plant}");
        // The kill is one failsafe: entered after it, left only once the restarted controller
        // was found. A host stall longer than the command timeout (100 ms) is another, counted
        // as such and left as soon as commands flow again; so the kill's is found by the
        // events' times, and every failsafe entered is left.
        let named = |e: &str| ev.named(e).into_iter().map(|r| r.t_ns).collect::<Vec<_>>();
        let (entered, left) = (named("failsafe_entered"), named("failsafe_left"));
        let found_again = named("peer_restarted")[0];
        let kills = entered.iter().position(|t| *t >= killed_ns);
        let kills = kills.unwrap_or_else(|| panic!("no failsafe after the kill: {}", ev.dump()));
        assert!(
            left.get(kills).is_some_and(|t| *t >= found_again),
            "the kill's failsafe was left before the new controller was found: {}",
            ev.dump()
        );
        assert_eq!(plant["failsafe_entries"], entered.len(), "{plant}");
        assert_eq!(plant["failsafe_exits"], left.len(), "{plant}");
        assert_eq!(entered.len(), left.len(), "{}", ev.dump());
    }

    /// `hil vehicle` and `hil bridge` on one host (MAVLink over UDP between them), the
    /// controller on `ctl_host`, in lockstep; the bridge's controller side over iceoryx2, or
    /// Zenoh to `zenoh`. The bridge's report and the vehicle's log.
    fn bridge_rig(
        d: &Domain,
        log: &Path,
        a: Option<&Host>,
        b: Option<&Host>,
        zenoh: Option<&str>,
    ) -> (serde_json::Value, Vec<u8>) {
        let port = free_tcp_port().to_string();
        let flight = ["--sync", "lockstep", "--duration", "3", "--json"];
        let listen = format!("udp-listen://127.0.0.1:{port}");
        let to = format!("udp://127.0.0.1:{port}");
        let mut v = flight.to_vec();
        v.extend(["--link", &listen, "--out", log.to_str().unwrap()]);
        let mut br = flight.to_vec();
        br.extend(["--link", &to, "--cmd-timeout", "5s"]);
        let mut c = flight.to_vec();
        if let Some(at) = zenoh {
            br.extend(["--transport", "zenoh", "--zenoh-listen", at]);
            c.extend(["--transport", "zenoh", "--zenoh-connect", at]);
        }
        let on = |h: Option<&Host>, sub: &str, args: &[&str]| match h {
            Some(h) => spawn_on(h, d, sub, args),
            None => d.spawn(sub, args),
        };
        // The vehicle speaks no iceoryx2: it takes none of the domain's options.
        let vehicle = match a {
            Some(h) => {
                let mut argv = vec!["vehicle"];
                argv.extend(&v);
                spawn_argv_on(h, d, &argv)
            }
            None => d.spawn("vehicle", &v),
        };
        let bridge = on(a, "bridge", &br);
        let ctl = on(b, "controller", &c);
        let vv = json_of(&vehicle.wait_with_output().unwrap(), "hil vehicle");
        let bv = json_of(&bridge.wait_with_output().unwrap(), "hil bridge");
        let cv = json_of(&ctl.wait_with_output().unwrap(), "hil controller");
        assert_eq!(vv["ended"], "completed", "{vv}");
        assert_eq!(cv["processes"]["controller"]["steps"], 3001, "{cv}");
        (bv, std::fs::read(log).unwrap())
    }

    #[test]
    fn the_bridge_over_zenoh_flies_with_a_controller_on_another_host_as_over_iceoryx2() {
        let pair = hosts();
        let dir = tempfile::tempdir().unwrap();
        let at = format!("tcp/{}:7447", pair.a.addr);
        let (d1, d2) = (Domain::new(), Domain::new());
        let (zb, zlog) = bridge_rig(
            &d1,
            &dir.path().join("zenoh.csv"),
            Some(&pair.a),
            Some(&pair.b),
            Some(&at),
        );
        let (_, ilog) = bridge_rig(&d2, &dir.path().join("iceoryx2.csv"), None, None, None);
        assert_eq!(zb["states"], 3001, "{zb}");
        assert_eq!(zb["commands"], 3001, "{zb}");
        assert_eq!(zb["failsafe_entries"], 0, "{zb}");
        assert!(zlog.len() > 1000);
        assert!(
            zlog == ilog,
            "the vehicle's log differs between the bridge over Zenoh and over iceoryx2"
        );
    }
}
