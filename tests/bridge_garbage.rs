//! Garbage into every link of `hil bridge`, each test starting the real binary: random datagrams
//! from a stranger's port, garbage from the peer's own address (random bytes, cut and bit-flipped
//! frames, other system ids, NaN and infinities, repeated and backward time stamps, oversized
//! datagrams), a 10 s flood at full speed, and the same garbage through a pseudo-terminal.
//!
//! What is asserted is counts and memory, never timings: every drop counted by its reason (exactly
//! where the garbage is made so that its fate is known, see [`Item`]), every state the controller
//! answered one that was sent valid (its own log, `hil controller --out`), the control rate as a
//! count of commands, and the bridge's resident memory flat across the flood.
//!
//! A flood holds [`FLOODS`] alone, so that it never shares this 2-core machine with another
//! flood or with the lockstep tests (which share it among themselves).

use std::collections::HashMap;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::process::Child;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use hil_bridge::ardupilot_json::{ApJsonPhysics, AttitudeField, SERVO_PACKET_LEN, ServoPacket};
use hil_bridge::codec::{BridgeCodec, Protocol};
use hil_bridge::frames::Origin;
use hil_bridge::mavlink_codec::{BridgeConfig, MavlinkBridge, MavlinkVehicle, VehicleConfig};
use hil_bridge::observation::{DropCounts, Observation};
use hil_record::runlog::{RunRow, read_file};
use hil_reference::Reference;
use serde_json::Value;

mod common;
use common::*;

/// The bound on every wait: far beyond what a loaded machine needs, so a hang fails the test.
const LIMIT: Duration = Duration::from_secs(120);
/// The bound on the wait for one answer in lockstep.
const ANSWER_LIMIT: Duration = Duration::from_secs(30);
/// The largest datagram the bridge reads (its READ_BUF); one byte more is oversized.
const READ_BUF: usize = 4096;
const MAGIC: u8 = 0xFD;

/// One flood at a time on this machine, and nothing else beside it: a flood takes a core and
/// the loops whose rate and tracking are counted need the other. (The lockstep tests share.)
static FLOODS: RwLock<()> = RwLock::new(());

fn flood_lock() -> std::sync::RwLockWriteGuard<'static, ()> {
    FLOODS.write().unwrap_or_else(|e| e.into_inner())
}

fn lockstep_lock() -> std::sync::RwLockReadGuard<'static, ()> {
    FLOODS.read().unwrap_or_else(|e| e.into_inner())
}

// ---------------------------------------------------------------------------------------------
// Randomness: splitmix64 with fixed seeds, so every run sends the same bytes.

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// In `lo..hi`.
    fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next() % (hi - lo) as u64) as usize
    }

    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn sym(&mut self, a: f64) -> f64 {
        (2.0 * self.unit() - 1.0) * a
    }

    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }

    /// Random bytes without a MAVLink start marker: nothing in them can begin a frame.
    fn bytes_without_magic(&mut self, n: usize) -> Vec<u8> {
        (0..n)
            .map(|_| {
                loop {
                    let b = self.next() as u8;
                    if b != MAGIC {
                        break b;
                    }
                }
            })
            .collect()
    }

    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.range(0, v.len())]
    }
}

// ---------------------------------------------------------------------------------------------
// Processes, /proc

/// A child whose stderr is collected, killed if still running when dropped.
struct Proc {
    name: &'static str,
    child: Child,
    err: Arc<Mutex<String>>,
    events: Events,
}

impl Proc {
    fn spawn(d: &Domain, name: &'static str, args: &[&str]) -> Self {
        let (mut child, events) = d.spawn_with_events(name, args);
        favour(child.id());
        let err = watch(&mut child);
        Self {
            name,
            child,
            err,
            events,
        }
    }

    /// Waits for an event named `event`.
    fn wait_for_event(&self, event: &str) {
        assert!(
            self.events.wait_for(event, LIMIT),
            "{}: no `{event}` event:\n{}\n{}",
            self.name,
            self.events.dump(),
            self.stderr()
        );
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn stderr(&self) -> String {
        self.err.lock().unwrap().clone()
    }

    fn wait_for_log(&self, needle: &str) {
        assert!(
            wait_for_text(&self.err, needle, LIMIT),
            "{}: no `{needle}` on stderr:\n{}",
            self.name,
            self.stderr()
        );
    }

    /// Waits for a successful exit; the `--json` report.
    fn report(&mut self) -> Value {
        let start = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if start.elapsed() > LIMIT {
                kill9(&mut self.child);
                panic!("{}: still running; stderr:\n{}", self.name, self.stderr());
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut out = String::new();
        io::Read::read_to_string(&mut self.child.stdout.take().unwrap(), &mut out).unwrap();
        assert!(
            status.success(),
            "{} failed ({status}); stderr:\n{}",
            self.name,
            self.stderr()
        );
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{}: {e}: {out}", self.name))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            kill9(&mut self.child);
        }
    }
}

/// Real-time processes first: `pid`'s main thread (the loop of `hil bridge`, `hil vehicle`,
/// `hil controller`) gets nice −10, if we may (root), and the flood runs at nice +10
/// ([`nice_this_thread`]): it still sends as fast as it is let, and it does not starve the
/// loops whose rate is counted. (Under autogroup scheduling this orders this test's own
/// processes only; other sessions' work is what [`assert_rate`] allows for.)
fn favour(pid: u32) {
    // SAFETY: setpriority takes plain integers; a refusal (not root) changes nothing.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, pid as libc::id_t, -10);
    }
}

/// Nice +10 for the calling thread only (Linux nice values are per thread).
fn nice_this_thread() {
    // SAFETY: plain integers; gettid names this thread.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 10);
    }
}

/// CPU time of `pid` (user + system), in clock ticks.
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // After the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<u64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .map(|v| v.parse().unwrap())
        .collect();
    f[0] + f[1]
}

/// (VmRSS, VmHWM) of `pid` in KiB.
fn memory_kib(pid: u32) -> (u64, u64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap_or_else(|| panic!("no {name} in /proc/{pid}/status"))
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// Samples the memory of `pid` every 200 ms until `stop`: the samples.
fn sample_memory(pid: u32, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<(u64, u64)>> {
    std::thread::spawn(move || {
        let mut v = vec![memory_kib(pid)];
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(200));
            v.push(memory_kib(pid));
        }
        v.push(memory_kib(pid));
        v
    })
}

/// The bridge's memory across a flood: resident and peak at the start and the largest growth.
#[derive(Debug)]
struct Memory {
    rss_start_kib: u64,
    rss_end_kib: u64,
    rss_max_kib: u64,
    hwm_start_kib: u64,
    hwm_end_kib: u64,
}

impl Memory {
    fn of(samples: &[(u64, u64)]) -> Self {
        let (first, last) = (samples[0], *samples.last().unwrap());
        Self {
            rss_start_kib: first.0,
            rss_end_kib: last.0,
            rss_max_kib: samples.iter().map(|s| s.0).max().unwrap(),
            hwm_start_kib: first.1,
            hwm_end_kib: last.1,
        }
    }

    /// Flat: neither the resident set nor its peak grew by 1 MiB over the flood. The bridge reads
    /// 2·10⁵ to 2·10⁶ datagrams in a flood: keeping one allocation per datagram (glibc's
    /// smallest chunk is 32 bytes) would grow it by 6 MiB or more. Its buffers are fixed and
    /// reserved at start (the 4 KiB read buffer, the MAVLink framer's 2 KiB, the JSON record's
    /// 4 KiB), so the allowance only absorbs page-granular noise; and the report's
    /// `loop_allocations` (the counting allocator) says the loop allocated nothing at all.
    fn assert_flat(&self) {
        let grew = self
            .rss_max_kib
            .max(self.rss_end_kib)
            .saturating_sub(self.rss_start_kib);
        let peak = self.hwm_end_kib.saturating_sub(self.hwm_start_kib);
        assert!(grew < 1024 && peak < 1024, "memory grew: {self:?}");
    }
}

/// The kernel's count of UDP datagrams that found no socket (/proc/net/snmp, Udp: NoPorts).
fn udp_no_ports() -> u64 {
    let snmp = std::fs::read_to_string("/proc/net/snmp").unwrap();
    let mut udp = snmp.lines().filter(|l| l.starts_with("Udp:"));
    let (names, values) = (udp.next().unwrap(), udp.next().unwrap());
    let i = names
        .split_whitespace()
        .position(|n| n == "NoPorts")
        .unwrap();
    values.split_whitespace().nth(i).unwrap().parse().unwrap()
}

fn drops_of(report: &Value) -> DropCounts {
    let d = &report["drops"];
    let n = |k: &str| {
        d[k].as_u64()
            .unwrap_or_else(|| panic!("no drops.{k} in {report}"))
    };
    DropCounts {
        malformed: n("malformed"),
        bad_crc: n("bad_crc"),
        other_system: n("other_system"),
        unused: n("unused"),
        bad_value: n("bad_value"),
        stale_time: n("stale_time"),
        future_time: n("future_time"),
        too_long: n("too_long"),
        bytes_skipped: n("bytes_skipped"),
    }
}

fn add(a: &mut DropCounts, b: &DropCounts) {
    a.malformed += b.malformed;
    a.bad_crc += b.bad_crc;
    a.other_system += b.other_system;
    a.unused += b.unused;
    a.bad_value += b.bad_value;
    a.stale_time += b.stale_time;
    a.future_time += b.future_time;
    a.too_long += b.too_long;
    a.bytes_skipped += b.bytes_skipped;
}

fn minus(a: &DropCounts, b: &DropCounts) -> DropCounts {
    DropCounts {
        malformed: a.malformed - b.malformed,
        bad_crc: a.bad_crc - b.bad_crc,
        other_system: a.other_system - b.other_system,
        unused: a.unused - b.unused,
        bad_value: a.bad_value - b.bad_value,
        stale_time: a.stale_time - b.stale_time,
        future_time: a.future_time - b.future_time,
        too_long: a.too_long - b.too_long,
        bytes_skipped: a.bytes_skipped - b.bytes_skipped,
    }
}

fn n(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

// ---------------------------------------------------------------------------------------------
// The vehicle's side of the wire, played by the test: valid states and garbage.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LinkKind {
    /// One item per datagram.
    Datagram,
    /// A byte stream: items follow each other with no boundary.
    Stream,
}

/// What a piece of garbage is. Every kind is made so that its fate is known exactly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Kind {
    /// A state with a fresh time stamp: must reach the controller.
    Valid,
    /// Random bytes that cannot start a frame (MAVLink: no 0xFD; JSON: printable text without
    /// braces or quotes).
    Noise,
    /// Any random bytes; their fate is what the codec alone makes of them.
    AnyBytes,
    /// A valid frame (or line) cut short.
    Truncated,
    /// A valid frame with one bit flipped where the checksum covers it.
    BitFlip,
    /// A valid frame whose length byte had a bit set: it claims more bytes than it has.
    LengthFlip,
    /// A valid state from system id 7 (the peer is 2).
    OtherSystem,
    /// A state with NaN, an infinity or an implausible value.
    BadValue,
    /// The last valid state again, byte for byte.
    Repeat,
    /// A valid state with a time stamp before (or at) the last one.
    Backward,
    /// A well-formed message the bridge does not use (a HEARTBEAT from the peer).
    Unused,
    /// A datagram of more than 4096 bytes that starts with a valid, fresh state.
    Oversized,
    /// JSON: a record longer than the 4096 bytes the bridge buffers (a stream only).
    Overlong,
    /// JSON: an object without the required fields.
    Incomplete,
}

/// One datagram, or one piece of a stream.
struct Item {
    kind: Kind,
    bytes: Vec<u8>,
    /// What the bridge must count for it.
    drops: DropCounts,
    /// For a valid state: its time stamp and the state the bridge must publish.
    state: Option<(u64, [f64; 12])>,
}

fn codec(protocol: Protocol) -> BridgeCodec {
    BridgeCodec::new(protocol, None, Origin::default(), 1000.0)
}

/// A bridge codec fed what the bridge is fed: the check of each item's own expectation.
struct Model {
    codec: BridgeCodec,
    link: LinkKind,
}

impl Model {
    fn new(protocol: Protocol, link: LinkKind) -> Self {
        Self {
            codec: codec(protocol),
            link,
        }
    }

    /// Feeds `bytes` as the bridge would: the drops and the states it gives.
    fn feed(&mut self, bytes: &[u8]) -> (DropCounts, Vec<Observation>) {
        let before = self.codec.drops();
        let mut got = Vec::new();
        if self.link == LinkKind::Datagram && bytes.len() > READ_BUF {
            // The wire drops it whole before any codec sees it.
            let d = DropCounts {
                too_long: 1,
                ..DropCounts::default()
            };
            return (d, got);
        }
        self.codec.feed(bytes, &mut |o| got.push(o));
        if self.link == LinkKind::Datagram {
            self.codec.end_datagram(&mut |o| got.push(o));
        }
        (minus(&self.codec.drops(), &before), got)
    }
}

/// The state `bytes` decodes to on their own, as a fresh bridge reads them.
fn decode_alone(protocol: Protocol, bytes: &[u8]) -> Observation {
    let mut m = Model::new(protocol, LinkKind::Datagram);
    let (d, got) = m.feed(bytes);
    assert_eq!(d.total(), 0, "a valid state is dropped: {d:?}");
    assert_eq!(got.len(), 1);
    got[0]
}

/// States near a hover at the paper's start: the controller's answer never cuts the motors.
fn calm_state(rng: &mut Rng) -> [f64; 12] {
    let start = Reference::paper().start();
    let mut s = [0.0; 12];
    for i in 0..3 {
        s[i] = start.p[i] + rng.sym(0.3);
        s[3 + i] = rng.sym(0.3);
        s[6 + i] = rng.sym(0.1);
        s[9 + i] = rng.sym(0.3);
    }
    s[8] += start.psi;
    s
}

struct Peer {
    protocol: Protocol,
    link: LinkKind,
    rng: Rng,
    hil: MavlinkVehicle,
    odometry: MavlinkVehicle,
    other: MavlinkVehicle,
    heartbeat: MavlinkBridge,
    euler: ApJsonPhysics,
    quaternion: ApJsonPhysics,
    last_t: Option<u64>,
    last_valid: Vec<u8>,
}

#[derive(Clone, Copy, PartialEq)]
enum Enc {
    Hil,
    Odometry,
    Other,
}

impl Peer {
    fn new(protocol: Protocol, link: LinkKind, seed: u64) -> Self {
        let vehicle = |sysid, odometry| {
            MavlinkVehicle::new(VehicleConfig {
                sysid,
                odometry,
                ..VehicleConfig::default()
            })
        };
        Self {
            protocol,
            link,
            rng: Rng(seed),
            hil: vehicle(2, false),
            odometry: vehicle(2, true),
            other: vehicle(7, false),
            heartbeat: MavlinkBridge::new(BridgeConfig {
                sysid: 2,
                compid: 200,
                ..BridgeConfig::default()
            }),
            euler: ApJsonPhysics::new(),
            quaternion: ApJsonPhysics::new().with_attitude(AttitudeField::Quaternion),
            last_t: None,
            last_valid: Vec::new(),
        }
    }

    fn mavlink(&self) -> bool {
        self.protocol == Protocol::Mavlink
    }

    fn stream(&self) -> bool {
        self.link == LinkKind::Stream
    }

    /// The kinds of garbage this protocol and link can carry.
    fn kinds(&self) -> Vec<Kind> {
        use Kind::*;
        let mut k = vec![Noise, Truncated, BadValue, Repeat, Backward];
        if self.mavlink() {
            k.extend([BitFlip, LengthFlip, OtherSystem, Unused]);
        } else {
            k.push(Incomplete);
        }
        match self.link {
            // On a stream a frame or record has no end but its own: random bytes can open one
            // that takes what follows, so only garbage whose fate is known goes there.
            LinkKind::Stream if !self.mavlink() => k.push(Overlong),
            LinkKind::Stream => {}
            LinkKind::Datagram => k.extend([AnyBytes, Oversized]),
        }
        k
    }

    fn mav_frame(&mut self, enc: Enc, t: u64, s: &[f64; 12]) -> Vec<u8> {
        let mut out = Vec::new();
        match enc {
            Enc::Hil => self.hil.encode_state(t, s, &mut out),
            Enc::Odometry => self.odometry.encode_state(t, s, &mut out),
            Enc::Other => self.other.encode_state(t, s, &mut out),
        }
        out
    }

    fn json_line(&mut self, quaternion: bool, t: u64, s: &[f64; 12]) -> Vec<u8> {
        let mut out = Vec::new();
        let accel = [0.0, 0.0, -9.81];
        let physics = if quaternion {
            &mut self.quaternion
        } else {
            &mut self.euler
        };
        physics.encode_state(t as f64 / 1e6, s, accel, &mut out);
        out
    }

    /// A valid state at `t` in whichever encoding.
    fn encode_valid(&mut self, t: u64) -> Vec<u8> {
        let s = calm_state(&mut self.rng);
        if self.mavlink() {
            let enc = if self.rng.chance(0.3) {
                Enc::Odometry
            } else {
                Enc::Hil
            };
            self.mav_frame(enc, t, &s)
        } else {
            let q = self.rng.chance(0.3);
            self.json_line(q, t, &s)
        }
    }

    /// A HIL_STATE_QUATERNION (the shortest state frame, so that on a stream the frame after a
    /// cut copy always completes the claimed length) at a fresh time, with no 0xFD after its
    /// magic: a cut or flipped copy refused at its start then hides no other frame start.
    fn clean_frame(&mut self) -> Vec<u8> {
        loop {
            let t = self.fresh_t();
            let s = calm_state(&mut self.rng);
            let f = self.mav_frame(Enc::Hil, t, &s);
            if !f[1..].contains(&MAGIC) {
                return f;
            }
        }
    }

    fn valid(&mut self, t: u64) -> Item {
        let mut bytes = self.encode_valid(t);
        if !self.mavlink() && !self.stream() {
            // ArduPilot takes a datagram with or without the newlines around the object.
            match self.rng.range(0, 4) {
                0 => bytes.retain(|b| *b != b'\n'),
                1 => {
                    bytes.remove(0);
                }
                _ => {}
            }
        }
        let obs = decode_alone(self.protocol, &bytes);
        assert_eq!(obs.time_usec, t);
        self.last_t = Some(t);
        self.last_valid = bytes.clone();
        Item {
            kind: Kind::Valid,
            bytes,
            drops: DropCounts::default(),
            state: Some((t, obs.state)),
        }
    }

    /// A time stamp after the last valid one and before the next on the 1 ms grid: a state
    /// at it that got through would show in the controller's log.
    fn fresh_t(&mut self) -> u64 {
        self.last_t.map_or(0, |t| t + 1) + self.rng.range(0, 999) as u64
    }

    fn garbage(&mut self, kind: Kind) -> Item {
        let mut d = DropCounts::default();
        let bytes = if self.mavlink() {
            self.mav_garbage(kind, &mut d)
        } else {
            self.json_garbage(kind, &mut d)
        };
        if kind == Kind::AnyBytes {
            let mut m = Model::new(self.protocol, self.link);
            let (got, states) = m.feed(&bytes);
            assert!(states.is_empty());
            d = got;
        }
        Item {
            kind,
            bytes,
            drops: d,
            state: None,
        }
    }

    fn mav_garbage(&mut self, kind: Kind, d: &mut DropCounts) -> Vec<u8> {
        let stream = self.stream();
        match kind {
            Kind::Noise => {
                let len = self.rng.range(1, 301);
                d.bytes_skipped = len as u64;
                self.rng.bytes_without_magic(len)
            }
            Kind::AnyBytes => {
                let len = self.rng.range(1, 601);
                self.rng.bytes(len)
            }
            Kind::Truncated => {
                let f = self.clean_frame();
                // On a stream the cut frame's header must be whole, so that what follows can
                // only fail its checksum; a datagram's end refuses it whatever is missing.
                let cut = self.rng.range(if stream { 10 } else { 1 }, f.len());
                if stream {
                    d.bad_crc = 1;
                } else {
                    d.malformed = 1;
                }
                d.bytes_skipped = cut as u64 - 1;
                f[..cut].to_vec()
            }
            Kind::BitFlip => {
                let mut f = self.clean_frame();
                loop {
                    // Not the magic, length, incompatibility flags or message id: those make
                    // it another kind of broken frame (see LengthFlip).
                    let i = *self.rng.pick(&[3, 4, 5, 6, 10, 10, 10, 10]);
                    let i = if i == 10 {
                        self.rng.range(10, f.len())
                    } else {
                        i
                    };
                    let flipped = f[i] ^ (1 << self.rng.range(0, 8));
                    if flipped != MAGIC {
                        f[i] = flipped;
                        break;
                    }
                }
                d.bad_crc = 1;
                d.bytes_skipped = f.len() as u64 - 1;
                f
            }
            Kind::LengthFlip => {
                let mut f = self.clean_frame();
                let len = f[1];
                let longer: Vec<u8> = (0..8)
                    .map(|b| len | (1 << b))
                    .filter(|&l| l != len && l != MAGIC)
                    .collect();
                f[1] = *self.rng.pick(&longer);
                d.bytes_skipped = f.len() as u64 - 1;
                if stream {
                    // What follows completes the claimed length and fails the checksum.
                    let pad = self.rng.bytes_without_magic(300);
                    d.bytes_skipped += pad.len() as u64;
                    d.bad_crc = 1;
                    f.extend(pad);
                } else {
                    d.malformed = 1;
                }
                f
            }
            Kind::OtherSystem => {
                let t = self.fresh_t();
                let s = calm_state(&mut self.rng);
                d.other_system = 1;
                self.mav_frame(Enc::Other, t, &s)
            }
            Kind::BadValue => {
                let t = self.fresh_t();
                let mut s = calm_state(&mut self.rng);
                let bad = *self.rng.pick(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY]);
                let enc = match self.rng.range(0, 6) {
                    0 => {
                        s[self.rng.range(6, 9)] = bad;
                        Enc::Hil
                    }
                    1 => {
                        s[self.rng.range(9, 12)] = bad;
                        Enc::Hil
                    }
                    2 => {
                        s[self.rng.range(9, 12)] = 2e3;
                        Enc::Hil
                    }
                    3 => {
                        s[self.rng.range(0, 2)] = 2e4;
                        Enc::Hil
                    }
                    4 => {
                        s[self.rng.range(0, 6)] = bad;
                        Enc::Odometry
                    }
                    _ => {
                        s[self.rng.range(0, 3)] = -2e4;
                        Enc::Odometry
                    }
                };
                d.bad_value = 1;
                self.mav_frame(enc, t, &s)
            }
            Kind::Repeat => {
                d.stale_time = 1;
                self.last_valid.clone()
            }
            Kind::Backward => {
                let last = self.last_t.expect("a valid state first");
                let t = last - self.rng.range(0, last.min(999) as usize + 1) as u64;
                d.stale_time = 1;
                self.encode_valid(t)
            }
            Kind::Unused => {
                let mut out = Vec::new();
                self.heartbeat
                    .encode_heartbeat(self.rng.chance(0.5), &mut out);
                d.unused = 1;
                out
            }
            Kind::Oversized => {
                let t = self.fresh_t();
                let mut f = self.encode_valid(t);
                let len = self.rng.range(READ_BUF + 1, 6001);
                let pad = self.rng.bytes(len - f.len());
                f.extend(pad);
                d.too_long = 1;
                f
            }
            k => unreachable!("{k:?} over MAVLink"),
        }
    }

    /// A state line written by hand, with `tokens` as its numbers (timestamp, gyro, accel,
    /// position, velocity, attitude).
    fn json_by_hand(tokens: &[String; 16]) -> Vec<u8> {
        let t = tokens;
        format!(
            "\n{{\"timestamp\":{},\"imu\":{{\"gyro\":[{},{},{}],\"accel_body\":[{},{},{}]}},\
             \"position\":[{},{},{}],\"velocity\":[{},{},{}],\"attitude\":[{},{},{}]}}\n",
            t[0],
            t[1],
            t[2],
            t[3],
            t[4],
            t[5],
            t[6],
            t[7],
            t[8],
            t[9],
            t[10],
            t[11],
            t[12],
            t[13],
            t[14],
            t[15]
        )
        .into_bytes()
    }

    fn json_garbage(&mut self, kind: Kind, d: &mut DropCounts) -> Vec<u8> {
        let stream = self.stream();
        match kind {
            Kind::Noise => {
                let len = self.rng.range(1, 200);
                let mut text: Vec<u8> = (0..len)
                    .map(|_| {
                        loop {
                            let b = self.rng.range(0x20, 0x7f) as u8;
                            if !matches!(b, b'{' | b'}' | b'"') {
                                break b;
                            }
                        }
                    })
                    .collect();
                if text.iter().all(|b| *b == b' ') {
                    text[0] = b'x';
                }
                if self.rng.chance(0.5) {
                    text.insert(0, b'\n');
                }
                // On a stream the newline is what ends it.
                if stream || self.rng.chance(0.5) {
                    text.push(b'\n');
                }
                d.malformed = 1;
                text
            }
            Kind::AnyBytes => {
                let len = self.rng.range(1, 601);
                self.rng.bytes(len)
            }
            Kind::Truncated => {
                let t = self.fresh_t();
                let mut line = self.encode_valid(t);
                line.retain(|b| *b != b'\n');
                // Without its closing brace at least: the object stays open.
                let cut = self.rng.range(1, line.len() - 1);
                line.truncate(cut);
                if self.rng.chance(0.5) {
                    line.insert(0, b'\n');
                }
                if stream {
                    line.push(b'\n');
                }
                d.malformed = 1;
                line
            }
            Kind::BadValue => {
                let t = self.fresh_t() as f64 / 1e6;
                let s = calm_state(&mut self.rng);
                // timestamp, gyro, accel, position, velocity, attitude (signs do not matter).
                let mut tokens: [String; 16] = std::array::from_fn(|i| match i {
                    0 => format!("{t}"),
                    1..=3 => format!("{}", s[8 + i]),
                    4 | 5 => "0".into(),
                    6 => "-9.81".into(),
                    _ => format!("{}", s[i - 7]),
                });
                let i = self.rng.range(0, 16);
                tokens[i] = if self.rng.chance(0.6) {
                    (*self
                        .rng
                        .pick(&["NaN", "Infinity", "-Infinity", "null", "1e999", "-1e999"]))
                    .to_owned()
                } else {
                    // Finite but not a quadrotor's (or not a run's time).
                    match i {
                        0 => (*self.rng.pick(&["-1", "2e9"])).to_owned(),
                        4..=6 => "2e4".into(),
                        7..=9 => "-2e4".into(),
                        // Rates, velocities, angles: past 1e3.
                        _ => "2e3".into(),
                    }
                };
                d.bad_value = 1;
                Self::json_by_hand(&tokens)
            }
            Kind::Repeat => {
                d.stale_time = 1;
                self.last_valid.clone()
            }
            Kind::Backward => {
                let last = self.last_t.expect("a valid state first");
                let t = last - self.rng.range(0, last.min(999) as usize + 1) as u64;
                d.stale_time = 1;
                self.encode_valid(t)
            }
            Kind::Oversized => {
                let t = self.fresh_t();
                let mut line = self.encode_valid(t);
                let len = self.rng.range(READ_BUF + 1, 6001);
                line.resize(len, b' ');
                d.too_long = 1;
                line
            }
            Kind::Overlong => {
                let pad = self.rng.range(READ_BUF + 100, 6000);
                let record = format!("{{\"pad\":\"{}\"}}", "a".repeat(pad));
                d.too_long = 1;
                d.bytes_skipped = record.len() as u64;
                format!("\n{record}\n").into_bytes()
            }
            Kind::Incomplete => {
                let t = self.fresh_t() as f64 / 1e6;
                d.malformed = 1;
                format!("\n{{\"timestamp\":{t},\"position\":[0,0,0]}}\n").into_bytes()
            }
            k => unreachable!("{k:?} over ArduPilot JSON"),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The bridge's answers, as the vehicle reads them.

/// Reads the bridge's commands: HIL_ACTUATOR_CONTROLS or 40-byte servo packets.
struct Answers {
    protocol: Protocol,
    link: LinkKind,
    mav: MavlinkVehicle,
    bytes: Vec<u8>,
    /// Commands decoded so far (MAVLink: their time stamps; JSON: none).
    times: Vec<Option<u64>>,
    /// JSON: the first packet that is not the idle start packet has come.
    started: bool,
}

impl Answers {
    fn new(protocol: Protocol, link: LinkKind) -> Self {
        Self {
            protocol,
            link,
            mav: MavlinkVehicle::new(VehicleConfig::default()),
            bytes: Vec::new(),
            times: Vec::new(),
            started: false,
        }
    }

    /// Takes what was read; the number of commands it held.
    fn take(&mut self, data: &[u8]) -> usize {
        let before = self.times.len();
        match self.protocol {
            Protocol::Mavlink => {
                let times = &mut self.times;
                self.mav.feed(data, &mut |f| times.push(Some(f.time_usec)));
            }
            Protocol::ArdupilotJson => {
                self.bytes.extend_from_slice(data);
                if self.link == LinkKind::Datagram && self.bytes.len() != SERVO_PACKET_LEN {
                    panic!("a {}-byte datagram from the bridge", self.bytes.len());
                }
                while self.bytes.len() >= SERVO_PACKET_LEN {
                    let p = ServoPacket::decode(&self.bytes[..SERVO_PACKET_LEN]).unwrap();
                    self.bytes.drain(..SERVO_PACKET_LEN);
                    // Before the first state the bridge resends an idle packet (PWM 1000) to
                    // start ArduPilot's physics; the first answer to a calm state is not idle.
                    if !self.started && p.pwm[..4] == [1000; 4] {
                        continue;
                    }
                    self.started = true;
                    self.times.push(None);
                }
            }
        }
        self.times.len() - before
    }
}

/// The vehicle's end of a link: a UDP socket or a pseudo-terminal's master.
trait VehicleEnd {
    fn send(&mut self, bytes: &[u8]);
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Option<usize>;
}

impl VehicleEnd for UdpSocket {
    fn send(&mut self, bytes: &[u8]) {
        UdpSocket::send(self, bytes).unwrap();
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Option<usize> {
        self.set_read_timeout(Some(timeout)).unwrap();
        match UdpSocket::recv(self, buf) {
            Ok(n) => Some(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                None
            }
            Err(e) => panic!("recv: {e}"),
        }
    }
}

/// A pseudo-terminal pair in raw mode: the test writes on the master, the bridge opens the slave.
struct Pty {
    master: OwnedFd,
    path: String,
    _slave: OwnedFd,
}

impl Pty {
    fn open() -> Self {
        let (mut master, mut slave) = (-1, -1);
        // SAFETY: two valid out-pointers; name, termios and winsize may be null.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            )
        };
        assert_eq!(rc, 0, "openpty: {}", io::Error::last_os_error());
        // SAFETY: openpty succeeded: both descriptors are open and ours alone.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        // Raw on our side too: no echo, no CR/LF mapping, no signals from ^C in the garbage.
        // SAFETY: tcgetattr fills the termios before it is read.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            assert_eq!(libc::tcgetattr(master.as_raw_fd(), &mut t), 0);
            libc::cfmakeraw(&mut t);
            assert_eq!(libc::tcsetattr(master.as_raw_fd(), libc::TCSANOW, &t), 0);
        }
        let path = std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd()))
            .unwrap()
            .to_string_lossy()
            .into_owned();
        Self {
            master,
            path,
            _slave: slave,
        }
    }

    fn poll(&self, events: libc::c_short, timeout: Duration) -> bool {
        let mut pfd = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events,
            revents: 0,
        };
        let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd.
        let r = unsafe { libc::poll(&mut pfd, 1, ms) };
        r > 0
    }
}

impl VehicleEnd for Pty {
    fn send(&mut self, mut bytes: &[u8]) {
        // The tty takes a few KiB at a time; the rest waits for the bridge to read.
        while !bytes.is_empty() {
            assert!(self.poll(libc::POLLOUT, LIMIT), "the pty never drained");
            // SAFETY: `bytes` is valid for its length.
            let n =
                unsafe { libc::write(self.master.as_raw_fd(), bytes.as_ptr().cast(), bytes.len()) };
            if n < 0 {
                let e = io::Error::last_os_error();
                assert!(
                    matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                    ),
                    "write: {e}"
                );
                continue;
            }
            bytes = &bytes[n as usize..];
        }
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Option<usize> {
        if !self.poll(libc::POLLIN, timeout) {
            return None;
        }
        // SAFETY: `buf` is valid for its length.
        let n = unsafe { libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        assert!(n > 0, "read: {}", io::Error::last_os_error());
        Some(n as usize)
    }
}

/// Reads until the command answering the state at `t` has come (MAVLink: its time stamp; JSON:
/// the next servo packet).
fn wait_answer(
    end: &mut dyn VehicleEnd,
    answers: &mut Answers,
    t: u64,
    bridge: &Proc,
    sent: &dyn Fn() -> String,
) {
    let deadline = Instant::now() + ANSWER_LIMIT;
    let mut buf = [0u8; 8192];
    let want = answers.times.len() + 1;
    loop {
        let done = match answers.protocol {
            Protocol::Mavlink => answers.times.contains(&Some(t)),
            Protocol::ArdupilotJson => answers.times.len() >= want,
        };
        if done {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "no answer to the state at {t} us: the bridge swallowed it; sent before it: {}; \
             bridge stderr:\n{}",
            sent(),
            bridge.stderr()
        );
        if let Some(k) = end.recv(&mut buf, Duration::from_millis(100)) {
            answers.take(&buf[..k]);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Garbage from the peer, one state at a time (lockstep): every count exact.

/// What a lockstep run sent, by kind: items, and the drops expected.
fn tally(items: &[Item]) -> (Vec<(Kind, usize)>, DropCounts) {
    let mut by_kind: HashMap<Kind, usize> = HashMap::new();
    let mut expected = DropCounts::default();
    for it in items {
        *by_kind.entry(it.kind).or_default() += 1;
        add(&mut expected, &it.drops);
    }
    let mut v: Vec<_> = by_kind.into_iter().collect();
    v.sort();
    (v, expected)
}

/// The controller's log against the states sent: every row one of them, bit for bit, finite.
fn check_rows(rows: &[RunRow], sent: &HashMap<u64, [f64; 12]>) {
    for (k, r) in rows.iter().enumerate() {
        assert!(
            r.t.is_finite() && r.state.iter().all(|v| v.is_finite()),
            "row {k}: {r:?}"
        );
        let t = (r.t * 1e6).round() as u64;
        assert_eq!(r.t, t as f64 / 1e6, "row {k}: t {} is not a sent time", r.t);
        let s = sent.get(&t).unwrap_or_else(|| {
            panic!("row {k}: the controller answered a state at {t} us that was never sent valid")
        });
        assert_eq!(&r.state, s, "row {k}: not the state sent at {t} us");
    }
}

/// The peer sends `steps` + 1 valid states 1 ms apart, each after a few pieces of garbage, and
/// waits for each one's answer. Returns the bridge's report, what was sent and the rows.
fn lockstep_run(
    protocol: Protocol,
    link: LinkKind,
    seed: u64,
    steps: u64,
) -> (Value, Vec<Item>, Vec<RunRow>, Value) {
    let d = Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let ctl_log = dir.path().join("ctl.csv");
    let duration = format!("{}", steps as f64 / 1000.0);
    let flight = ["--duration", &duration, "--sync", "lockstep", "--json"];
    let (mut end, url): (Box<dyn VehicleEnd>, String) = match link {
        LinkKind::Datagram => {
            let port = free_udp_port();
            let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
            sock.connect(("127.0.0.1", port)).unwrap();
            (Box::new(sock), format!("udp-listen://127.0.0.1:{port}"))
        }
        LinkKind::Stream => {
            let pty = Pty::open();
            let url = format!("serial://{}?baud=921600", pty.path);
            (Box::new(pty), url)
        }
    };
    let mut bargs = flight.to_vec();
    bargs.extend(["--link", &url, "--protocol", protocol.name()]);
    // Lockstep waits for each state: no wall-clock watchdog may cut in on a loaded machine.
    bargs.extend(["--cmd-timeout", "60s", "--state-timeout", "60s"]);
    let mut bridge = Proc::spawn(&d, "bridge", &bargs);
    bridge.wait_for_log(" over ");
    let mut cargs = flight.to_vec();
    cargs.extend(["--out", ctl_log.to_str().unwrap()]);
    let mut controller = Proc::spawn(&d, "controller", &cargs);
    bridge.wait_for_event("peer_found");
    // A state sent before the bridge has a controller is not kept for it unless it is the
    // newest: the peer here sends each state once, so it waits for the controller first.
    bridge.wait_for_event("peer_found");

    let mut peer = Peer::new(protocol, link, seed);
    let kinds = peer.kinds();
    let mut model = Model::new(protocol, link);
    let mut answers = Answers::new(protocol, link);
    let mut items = Vec::new();
    for k in 0..=steps {
        let mut batch = Vec::new();
        if k > 0 {
            for _ in 0..peer.rng.range(0, 7) {
                let kind = *peer.rng.pick(&kinds);
                batch.push(peer.garbage(kind));
            }
        }
        batch.push(peer.valid(k * 1000));
        // The codec agrees with what the items were made to be (a check of this test, not of
        // the bridge): item by item on a datagram link, batch by batch on a stream, where a
        // cut frame is refused once the bytes after it fail its checksum.
        let (mut got, mut want, mut states) =
            (DropCounts::default(), DropCounts::default(), Vec::new());
        for it in &batch {
            let (d, s) = model.feed(&it.bytes);
            if link == LinkKind::Datagram {
                assert_eq!(d, it.drops, "{:?}: {:?}", it.kind, it.bytes);
            }
            add(&mut got, &d);
            add(&mut want, &it.drops);
            states.extend(s.iter().map(|o| (o.time_usec, o.state)));
            end.send(&it.bytes);
        }
        assert_eq!(got, want, "step {k}");
        assert_eq!(
            states,
            vec![batch.last().unwrap().state.unwrap()],
            "step {k}"
        );
        let sent = || {
            let start = items.len().saturating_sub(8);
            let kinds: Vec<Kind> = items[start..]
                .iter()
                .chain(&batch)
                .map(|it| it.kind)
                .collect();
            format!("{kinds:?}")
        };
        wait_answer(end.as_mut(), &mut answers, k * 1000, &bridge, &sent);
        items.extend(batch);
    }
    let b = bridge.report();
    let c = controller.report();
    (b, items, read_file(&ctl_log).unwrap(), c)
}

fn garbage_from_the_peer(protocol: Protocol, link: LinkKind, seed: u64) {
    let _shared = lockstep_lock();
    let steps = 300;
    let (b, items, rows, c) = lockstep_run(protocol, link, seed, steps);
    let (by_kind, expected) = tally(&items);
    eprintln!(
        "{} over {link:?}: sent {by_kind:?}; expected drops {expected:?}; bridge drops {}",
        protocol.name(),
        b["drops"]
    );
    assert_eq!(n(&b["states"]), steps + 1, "{b}");
    assert_eq!(n(&b["commands"]), steps + 1, "{b}");
    assert_eq!(drops_of(&b), expected, "{b}");
    assert_eq!(n(&b["foreign_datagrams"]), 0, "{b}");
    assert_eq!(n(&b["failsafe_entries"]), 0, "{b}");
    assert_eq!(b["loop_allocations"], 0, "{b}");
    let ctl = &c["processes"]["controller"];
    assert_eq!(ctl["rejected_samples"], 0, "{c}");
    // Every state answered is one sent valid, in order, and every valid one was answered.
    let sent: HashMap<u64, [f64; 12]> = items.iter().filter_map(|it| it.state).collect();
    check_rows(&rows, &sent);
    assert_eq!(rows.len() as u64, steps + 1);
    for (k, r) in rows.iter().enumerate() {
        assert_eq!((r.t * 1e6).round() as u64, k as u64 * 1000);
    }
}

#[test]
fn bad_input_from_the_peers_address_over_udp_mavlink_is_counted_by_reason_never_forwarded() {
    garbage_from_the_peer(Protocol::Mavlink, LinkKind::Datagram, 1);
}

#[test]
fn bad_input_from_the_peers_address_over_udp_ardupilot_json_is_counted_never_forwarded() {
    garbage_from_the_peer(Protocol::ArdupilotJson, LinkKind::Datagram, 2);
}

#[test]
fn bad_input_through_a_pseudo_terminal_over_mavlink_is_counted_and_never_forwarded() {
    garbage_from_the_peer(Protocol::Mavlink, LinkKind::Stream, 3);
}

#[test]
fn bad_input_through_a_pseudo_terminal_over_ardupilot_json_is_counted_and_never_forwarded() {
    garbage_from_the_peer(Protocol::ArdupilotJson, LinkKind::Stream, 4);
}

// ---------------------------------------------------------------------------------------------
// Floods: 10 s at full speed, free sync.

/// Where a flood is: before it, in it, after it.
const BEFORE: usize = 0;
const DURING: usize = 1;
const AFTER: usize = 2;

/// Counts the bridge's commands arriving at the peer's socket until `stop`, by the phase of
/// the flood they arrived in. The socket's queue is made large (4 MiB, seconds of commands), so
/// that this thread falling behind on a loaded machine loses none.
fn count_answers(
    sock: UdpSocket,
    protocol: Protocol,
    stop: Arc<AtomicBool>,
    phase: Arc<AtomicUsize>,
) -> std::thread::JoinHandle<[u64; 3]> {
    let size: libc::c_int = 4 << 20;
    // SAFETY: a valid socket and a c_int option value of the length given.
    unsafe {
        libc::setsockopt(
            sock.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&raw const size).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
    std::thread::spawn(move || {
        let mut answers = Answers::new(protocol, LinkKind::Datagram);
        answers.started = true;
        let mut counts = [0u64; 3];
        let mut buf = [0u8; 2048];
        let mut end = sock;
        while !stop.load(Ordering::Relaxed) {
            if let Some(k) = VehicleEnd::recv(&mut end, &mut buf, Duration::from_millis(50)) {
                counts[phase.load(Ordering::Relaxed)] += answers.take(&buf[..k]) as u64;
            }
        }
        counts
    })
}

/// The CPU share of one core `pid` had between [`CpuShare::start`] and [`CpuShare::of`].
struct CpuShare {
    ticks: u64,
    at: Instant,
}

impl CpuShare {
    fn start(pid: u32) -> Self {
        Self {
            ticks: cpu_ticks(pid),
            at: Instant::now(),
        }
    }

    fn of(&self, pid: u32) -> f64 {
        // USER_HZ is 100 on Linux.
        (cpu_ticks(pid) - self.ticks) as f64 / 100.0 / self.at.elapsed().as_secs_f64()
    }
}

/// A 1 kHz sleeper beside a rig, at the rig's priority: the share of 1 ms periods it ran in at
/// all (missed ones skipped, as the rig's loops skip them), until `stop`. That is what this
/// machine gives a real-time loop that sleeps to its deadlines right now: 1 when idle.
fn canary(stop: Arc<AtomicBool>) -> std::thread::JoinHandle<f64> {
    std::thread::spawn(move || {
        // SAFETY: plain integers; gettid names this thread. Refused without root, as for the rig.
        unsafe {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS, tid, -10);
        }
        let start = Instant::now();
        let (mut next, mut ran) = (1u64, 0u64);
        while !stop.load(Ordering::Relaxed) {
            let deadline = start + Duration::from_millis(next);
            std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
            ran += 1;
            next = start.elapsed().as_millis() as u64 + 1;
        }
        ran as f64 / start.elapsed().as_millis() as f64
    })
}

/// The bridge kept its control rate through a flood: `answers` commands came in the flood's
/// `periods` control periods, while the bridge had `cpu` of a core.
///
/// A flood at full speed saturates the bridge (the kernel drops from its full queue), so it
/// wants a whole core; a machine busy with other work gives it less, and no process keeps a
/// rate it is not run for. In every control period in which it runs at all, the bridge sends
/// the command due (its loop checks the deadline after every datagram, and the wire never
/// keeps it past the deadline), so a correct bridge sends at least its share of the core times
/// the periods. With a tenth for scheduling; on an idle machine (share 1) this is 90 % of
/// rate × time.
fn assert_rate(answers: u64, periods: u64, cpu: f64, report: &Value) {
    let floor = (0.9 * cpu.min(1.0) * periods as f64) as u64;
    assert!(
        answers >= floor,
        "{answers} commands in {periods} periods with {cpu:.2} of a core (floor {floor}): {report}"
    );
}

/// The flood's garbage, made beforehand (time-independent: refused whatever the time), with
/// the drops each costs once state 0 is in.
fn flood_pool(peer: &mut Peer, state0: &[u8], n: usize) -> Vec<Item> {
    let kinds: Vec<Kind> = peer
        .kinds()
        .into_iter()
        .filter(|k| *k != Kind::Oversized)
        .collect();
    let mut model = Model::new(peer.protocol, LinkKind::Datagram);
    assert_eq!(model.feed(state0).1.len(), 1);
    // Each item costs exactly one drop event, so that what the kernel may drop from a full
    // queue leaves an exact count: drops + states + kernel drops = datagrams sent.
    let mut pool: Vec<Item> = Vec::new();
    while pool.len() < n {
        // A few oversized ones: each is 4 to 6 KiB of copying for both sides.
        let kind = if pool.len() % 100 == 99 {
            Kind::Oversized
        } else {
            *peer.rng.pick(&kinds)
        };
        let it = peer.garbage(kind);
        if it.drops.total() == 1 {
            pool.push(it);
        }
    }
    for it in &mut pool {
        let (got, states) = model.feed(&it.bytes);
        assert!(states.is_empty(), "{:?}", it.kind);
        assert_eq!(got, it.drops, "{:?}", it.kind);
        // The oversized ones start with a state at a time that is stale by the time it is
        // sent, so that one passed through the wire by mistake shows as stale_time instead.
        it.drops = got;
    }
    pool
}

#[derive(Debug, Default)]
struct Flood {
    valid_sent: u64,
    garbage_sent: u64,
    by_kind: Vec<(Kind, usize)>,
    expected: DropCounts,
    /// Commands that reached the peer before, during and after the flood.
    answers: [u64; 3],
    kernel_drops: u64,
    /// The bridge's CPU time over the flood, as a share of one core.
    bridge_cpu: f64,
    /// Control periods in the flood.
    periods: u64,
}

/// Free sync, the test as the peer (`udp-listen` bridge): valid states at 1 kHz for `seconds`,
/// and between them, for 10 s from 0.5 s on, the pool at full speed from the same
/// socket. The bridge's and controller's reports, what was sent, the rows, and the memory.
fn flood_from_the_peer(protocol: Protocol, seed: u64) -> (Value, Value, Flood, Memory) {
    let seconds = 11u64;
    let steps = seconds * 1000;
    let (flood_from, flood_to) = (500, 10_500);
    let d = Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let ctl_log = dir.path().join("ctl.csv");
    let port = free_udp_port();
    let duration = seconds.to_string();
    let flight = ["--duration", &duration, "--sync", "free", "--json"];
    let url = format!("udp-listen://127.0.0.1:{port}");
    let mut bargs = flight.to_vec();
    bargs.extend(["--link", &url, "--protocol", protocol.name()]);
    // Watchdogs above this loaded machine's stalls: the rate is counted, not guarded. (After
    // a state timeout the bridge takes a clock that goes back for a restarted vehicle, and
    // the pool's stale states would then be one.)
    bargs.extend(["--cmd-timeout", "1s", "--state-timeout", "1s"]);
    let mut bridge = Proc::spawn(&d, "bridge", &bargs);
    bridge.wait_for_log(" over ");
    let mut cargs = flight.to_vec();
    cargs.extend(["--out", ctl_log.to_str().unwrap()]);
    let mut controller = Proc::spawn(&d, "controller", &cargs);
    bridge.wait_for_event("peer_found");

    let mut peer = Peer::new(protocol, LinkKind::Datagram, seed);
    let valid: Vec<Item> = (0..=steps).map(|k| peer.valid(k * 1000)).collect();
    // Stale once state 0 is in: a Repeat of state 0, Backward at t = 0.
    peer.last_t = Some(0);
    peer.last_valid = valid[0].bytes.clone();
    let pool = flood_pool(&mut peer, &valid[0].bytes, 4000);

    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", port)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let phase = Arc::new(AtomicUsize::new(BEFORE));
    let counter = count_answers(
        sock.try_clone().unwrap(),
        protocol,
        Arc::clone(&stop),
        Arc::clone(&phase),
    );
    let mut f = Flood {
        periods: flood_to - flood_from,
        ..Flood::default()
    };
    let mut sent_kinds: HashMap<Kind, usize> = HashMap::new();
    let mut memory = None;
    let stop_mem = Arc::new(AtomicBool::new(false));
    let mut cpu = CpuShare::start(bridge.pid());
    // This thread is the flood: it yields to the loops whose rate is counted.
    nice_this_thread();
    let start = Instant::now();
    let mut k = 0u64;
    let mut g = 0usize;
    while k <= steps {
        let due = start + Duration::from_millis(k);
        let now = Instant::now();
        if now >= due {
            if k == flood_from {
                memory = Some(sample_memory(bridge.pid(), Arc::clone(&stop_mem)));
                cpu = CpuShare::start(bridge.pid());
                phase.store(DURING, Ordering::Relaxed);
            }
            if k == flood_to {
                phase.store(AFTER, Ordering::Relaxed);
                stop_mem.store(true, Ordering::Relaxed);
                f.bridge_cpu = cpu.of(bridge.pid());
            }
            if k == steps {
                // The flood has been over for a second: the queue is drained, the count final.
                f.kernel_drops = kernel_drops(port).expect("the bridge's socket");
            }
            sock.send(&valid[k as usize].bytes).unwrap();
            f.valid_sent += 1;
            k += 1;
        } else if (flood_from..flood_to).contains(&k) {
            let it = &pool[g % pool.len()];
            g += 1;
            sock.send(&it.bytes).unwrap();
            f.garbage_sent += 1;
            *sent_kinds.entry(it.kind).or_default() += 1;
            add(&mut f.expected, &it.drops);
        } else {
            std::thread::sleep((due - now).min(Duration::from_micros(200)));
        }
    }
    let b = bridge.report();
    let c = controller.report();
    stop.store(true, Ordering::Relaxed);
    f.answers = counter.join().unwrap();
    let mut by_kind: Vec<_> = sent_kinds.into_iter().collect();
    by_kind.sort();
    f.by_kind = by_kind;
    let memory = Memory::of(&memory.unwrap().join().unwrap());
    let rows = read_file(&ctl_log).unwrap();
    eprintln!(
        "{} flood from the peer: {f:?}; bridge {b}; memory {memory:?}; {} rows",
        protocol.name(),
        rows.len()
    );
    let sent: HashMap<u64, [f64; 12]> = valid.iter().filter_map(|it| it.state).collect();
    check_rows(&rows, &sent);
    (b, c, f, memory)
}

fn assert_flood_from_the_peer(protocol: Protocol, seed: u64) {
    let _one = flood_lock();
    let (b, c, f, memory) = flood_from_the_peer(protocol, seed);
    let steps = f.valid_sent;
    let got = drops_of(&b);
    let states = n(&b["states"]);
    // Each datagram the bridge read cost exactly one drop (garbage) or was published (a
    // state); the kernel dropped the rest from the full queue (the sender outruns the reader).
    assert_eq!(
        got.total() + states + f.kernel_drops,
        f.garbage_sent + f.valid_sent,
        "{b}"
    );
    if f.kernel_drops == 0 {
        // Every datagram reached the bridge: each one's drops, by reason, exactly.
        assert_eq!(got, f.expected, "{b}");
        assert_eq!(states, steps, "{b}");
    }
    for (name, got, sent) in [
        ("malformed", got.malformed, f.expected.malformed),
        ("bad_crc", got.bad_crc, f.expected.bad_crc),
        ("other_system", got.other_system, f.expected.other_system),
        ("unused", got.unused, f.expected.unused),
        ("bad_value", got.bad_value, f.expected.bad_value),
        ("stale_time", got.stale_time, f.expected.stale_time),
        ("too_long", got.too_long, f.expected.too_long),
    ] {
        assert!(got <= sent, "{name}: {got} counted, {sent} sent: {b}");
        assert!(sent == 0 || got > 0, "{name}: none counted of {sent}: {b}");
    }
    // The control rate is kept through the flood: a command every millisecond, on the
    // bridge's clock, while garbage and states come on the peer's.
    assert_rate(f.answers[DURING], f.periods, f.bridge_cpu, &b);
    assert!(n(&b["actuations"]) >= f.answers.iter().sum(), "{b}");
    assert_eq!(n(&b["foreign_datagrams"]), 0, "{b}");
    assert_eq!(n(&b["state_timeouts"]), 0, "{b}");
    assert_eq!(b["loop_allocations"], 0, "{b}");
    assert_eq!(c["processes"]["controller"]["rejected_samples"], 0, "{c}");
    memory.assert_flat();
}

#[test]
fn flood_from_the_peer_over_mavlink_for_10_s_keeps_the_rate_counts_every_drop_memory_flat() {
    assert_flood_from_the_peer(Protocol::Mavlink, 5);
}

#[test]
fn flood_from_the_peer_over_ardupilot_json_for_10_s_keeps_the_rate_counts_every_drop() {
    assert_flood_from_the_peer(Protocol::ArdupilotJson, 6);
}

// ---------------------------------------------------------------------------------------------
// Strangers: datagrams from another port than the peer's.

/// Sends random datagrams (random bytes, and valid-looking states at fresh times from the peer's
/// system id) to `to` as fast as it can until `stop`: how many were sent.
fn stranger(to: SocketAddr, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        nice_this_thread();
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut peer = Peer::new(Protocol::Mavlink, LinkKind::Datagram, 99);
        let pool: Vec<Vec<u8>> = (0..1000)
            .map(|i| {
                if i % 2 == 0 {
                    let len = peer.rng.range(1, 1500);
                    peer.rng.bytes(len)
                } else {
                    // A state far from any real one, at a time ahead of the flight's.
                    let mut s = calm_state(&mut peer.rng);
                    s[2] += 50.0;
                    peer.mav_frame(Enc::Hil, 1_000_000_000 + i as u64, &s)
                }
            })
            .collect();
        let mut sent = 0u64;
        while !stop.load(Ordering::Relaxed) {
            for d in &pool {
                // An unconnected socket: the ICMP port-unreachable answers are not reported.
                if sock.send_to(d, to).is_ok() {
                    sent += 1;
                }
            }
        }
        sent
    })
}

/// The stranger's flood was one: it sent more than twice the datagrams the peer sent in the
/// whole flight, measured side by side in the same run. Its own rate is the machine's, not the
/// rig's (180 000 and more in 10 s on a quiet machine, 46 000 with both cores busy), so it is
/// not asserted.
fn assert_flood(sent: u64, peer_sent: u64) {
    assert!(
        sent > 2 * peer_sent,
        "the flood sent {sent}, the peer {peer_sent}: not a flood"
    );
}

/// The whole rig in free sync (`hil vehicle` listening, `hil bridge` on `udp://` bound to a
/// known port, `hil controller`), fl, 12 s; a stranger floods the bridge's port for 10 s.
#[test]
fn stranger_flooding_the_bridges_udp_port_is_refused_and_the_flight_flies_on() {
    let _one = flood_lock();
    let d = Domain::new();
    let (vport, bport) = (free_udp_port(), free_udp_port());
    let flight = [
        "--law",
        "fl",
        "--duration",
        "12",
        "--sync",
        "free",
        "--json",
    ];
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("rig.csv");
    let listen = format!("udp-listen://127.0.0.1:{vport}");
    let to = format!("udp://127.0.0.1:{vport}");
    let bind = format!("127.0.0.1:{bport}");
    // The controller first, ready before the vehicle starts flying: a free vehicle flies from
    // the bridge's first command, disarmed until the controller's first, so a controller still
    // starting would let it fall for as long (a loaded machine: a tenth of a second, 30 cm).
    let mut controller = Proc::spawn(&d, "controller", &flight);
    controller.wait_for_log("waiting for the plant");
    let mut vargs = flight.to_vec();
    vargs.extend(["--link", &listen, "--out", log.to_str().unwrap()]);
    let mut vehicle = Proc::spawn(&d, "vehicle", &vargs);
    vehicle.wait_for_log(" over ");
    let mut bargs = flight.to_vec();
    bargs.extend(["--link", &to, "--bind", &bind, "--cmd-timeout", "500ms"]);
    let mut bridge = Proc::spawn(&d, "bridge", &bargs);
    bridge.wait_for_log(&format!("udp {bind} -> 127.0.0.1:{vport}"));
    std::thread::sleep(Duration::from_secs(1));
    let no_ports = udp_no_ports();
    let stop = Arc::new(AtomicBool::new(false));
    let memory = sample_memory(bridge.pid(), Arc::clone(&stop));
    let machine = canary(Arc::clone(&stop));
    let flood = stranger(bind.parse().unwrap(), Arc::clone(&stop));
    std::thread::sleep(Duration::from_secs(10));
    stop.store(true, Ordering::Relaxed);
    let sent = flood.join().unwrap();
    let memory = Memory::of(&memory.join().unwrap());
    let share = machine.join().unwrap();
    let refused = udp_no_ports() - no_ports;
    let v = vehicle.report();
    let b = bridge.report();
    let c = controller.report();
    eprintln!(
        "stranger -> udp:// bridge: sent {sent}, kernel NoPorts +{refused}; a 1 kHz sleeper ran \
         in {share:.3} of the periods; bridge {b}; vehicle {v}; memory {memory:?}"
    );
    assert_eq!(v["ended"], "completed", "{v}");
    // The bridge's socket is connected to the vehicle: the kernel matches no socket for a
    // stranger's datagram (NoPorts) and answers port-unreachable; nothing reaches the bridge,
    // not one datagram to count.
    assert_flood(sent, n(&b["states"]));
    assert_eq!(n(&b["foreign_datagrams"]), 0, "{b}");
    // NoPorts is the machine's: other tests add to it; loopback loses none of ours.
    assert!(refused >= sent, "{refused} refused of {sent}");
    let drops = drops_of(&b);
    assert_eq!(
        drops.total() - drops.stale_time,
        0,
        "only the vehicle's frames reached the decoder: {b}"
    );
    assert_eq!(drops.bytes_skipped, 0, "{b}");
    assert_eq!(b["loop_allocations"], 0, "{b}");
    // The flight: completed, no failsafe, and at the end (12 s) as close to the reference as
    // without a flood: 1.9 mm measured here either way, the HIL_STATE_QUATERNION position
    // quantization (1.1 cm × 0.75 cm) fed back.
    assert_eq!(v["ended"], "completed", "{v}");
    let steps = n(&v["steps"]);
    assert_eq!(steps, 12_000, "{v}");
    // The rate: a command received, a state published, a command sent every millisecond (with
    // a tenth for scheduling) of what the machine gave a 1 kHz loop through the flood; nothing
    // of the flood reaches the bridge, so only the machine's load can cost it periods. The
    // vehicle's applied commands are fewer in free mode and no measure of the flood: two that
    // come in one tick (the chain's jitter, which a 1 kHz sleeper does not see) are one applied
    // and one superseded (seen: 10 344 applied of 11 590 sent, none lost).
    let floor = (0.9 * share * steps as f64) as u64;
    assert!(n(&v["commands_received"]) >= floor, "floor {floor}: {v}");
    assert!(n(&v["commands"]) <= n(&v["commands_received"]), "{v}");
    let final_error = v["final_position_error_m"].as_f64().unwrap();
    assert!(
        final_error < 0.005,
        "final position error {final_error} m: {v}"
    );
    assert_eq!(n(&b["failsafe_entries"]), 0, "{b}");
    assert_eq!(n(&b["state_timeouts"]), 0, "{b}");
    assert!(n(&b["actuations"]) >= floor, "floor {floor}: {b}");
    assert!(n(&b["states"]) >= floor, "floor {floor}: {b}");
    // Through the flood (from about 1 s to 11 s of the flight) the tracking is a free rig's:
    // at most 3.7 mm between 2 s and 11 s measured here without a flood, 2.0 to 3.7 mm with
    // it; the bound leaves room for a loaded machine's scheduling, not for a state that got
    // through (the stranger's are 50 m up).
    let rows = read_file(&log).unwrap();
    let error = |r: &RunRow| {
        (0..3)
            .map(|i| (r.state[i] - r.reference[i]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let by_second: Vec<f64> = (0..12)
        .map(|s| {
            rows.iter()
                .filter(|r| r.t >= s as f64 && r.t < s as f64 + 1.0)
                .map(error)
                .fold(0.0, f64::max)
        })
        .collect();
    eprintln!("largest position error in each second of the flight (m): {by_second:.4?}");
    let flood_error = rows
        .iter()
        .filter(|r| (2.0..11.0).contains(&r.t))
        .map(error)
        .fold(0.0, f64::max);
    assert!(
        flood_error < 0.02,
        "position error {flood_error} m in the flood: {v}"
    );
    assert_eq!(c["processes"]["controller"]["rejected_samples"], 0, "{c}");
    memory.assert_flat();
}

/// `udp-listen`: the first sender is the peer, every other one is refused and counted. The test
/// is the peer (states at 1 kHz); a stranger floods for 10 s, and in the middle of it the peer
/// falls silent for a second.
#[test]
fn stranger_flooding_a_listening_bridge_is_counted_and_cannot_hold_off_the_state_timeout() {
    let _one = flood_lock();
    let seconds = 11u64;
    let steps = seconds * 1000;
    let (silent_from, silent_to) = (5000, 6000);
    let d = Domain::new();
    let dir = tempfile::tempdir().unwrap();
    let ctl_log = dir.path().join("ctl.csv");
    let port = free_udp_port();
    let duration = seconds.to_string();
    let flight = ["--duration", &duration, "--sync", "free", "--json"];
    let url = format!("udp-listen://127.0.0.1:{port}");
    let mut bargs = flight.to_vec();
    bargs.extend(["--link", &url, "--cmd-timeout", "1s"]);
    let mut bridge = Proc::spawn(&d, "bridge", &bargs);
    bridge.wait_for_log(" over ");
    let mut cargs = flight.to_vec();
    cargs.extend(["--out", ctl_log.to_str().unwrap()]);
    let mut controller = Proc::spawn(&d, "controller", &cargs);
    bridge.wait_for_event("peer_found");

    let mut peer = Peer::new(Protocol::Mavlink, LinkKind::Datagram, 7);
    let valid: Vec<Item> = (0..=steps).map(|k| peer.valid(k * 1000)).collect();
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", port)).unwrap();
    let stop_answers = Arc::new(AtomicBool::new(false));
    let phase = Arc::new(AtomicUsize::new(BEFORE));
    let counter = count_answers(
        sock.try_clone().unwrap(),
        Protocol::Mavlink,
        Arc::clone(&stop_answers),
        Arc::clone(&phase),
    );
    let stop = Arc::new(AtomicBool::new(false));
    let (flood_from, flood_to) = (500, 10_500);
    let mut flood = None;
    let mut memory = None;
    let mut cpu = CpuShare::start(bridge.pid());
    let mut bridge_cpu = 0.0;
    let (mut valid_sent, mut kernel) = (0u64, 0u64);
    let start = Instant::now();
    let mut k = 0u64;
    while k <= steps {
        let due = start + Duration::from_millis(k);
        let now = Instant::now();
        if now < due {
            std::thread::sleep((due - now).min(Duration::from_micros(200)));
            continue;
        }
        if k == flood_from {
            // The peer's state 0 went half a second ago: the bridge knows its peer.
            memory = Some(sample_memory(bridge.pid(), Arc::clone(&stop)));
            cpu = CpuShare::start(bridge.pid());
            phase.store(DURING, Ordering::Relaxed);
            flood = Some(stranger(
                SocketAddr::from(([127, 0, 0, 1], port)),
                Arc::clone(&stop),
            ));
        }
        if k == flood_to {
            stop.store(true, Ordering::Relaxed);
            phase.store(AFTER, Ordering::Relaxed);
            bridge_cpu = cpu.of(bridge.pid());
        }
        if k == steps {
            kernel = kernel_drops(port).expect("the bridge's socket");
        }
        if !(silent_from..silent_to).contains(&k) {
            sock.send(&valid[k as usize].bytes).unwrap();
            valid_sent += 1;
        }
        k += 1;
    }
    let sent = flood.unwrap().join().unwrap();
    let memory = Memory::of(&memory.unwrap().join().unwrap());
    let b = bridge.report();
    let c = controller.report();
    stop_answers.store(true, Ordering::Relaxed);
    let answers = counter.join().unwrap();
    let rows = read_file(&ctl_log).unwrap();
    let sent_states: HashMap<u64, [f64; 12]> = valid.iter().filter_map(|it| it.state).collect();
    check_rows(&rows, &sent_states);
    eprintln!(
        "stranger -> udp-listen bridge: sent {sent}, kernel drops {kernel}, peer states \
         {valid_sent}, answers {answers:?}, bridge cpu {bridge_cpu:.2}; bridge {b}; memory \
         {memory:?}"
    );
    let foreign = n(&b["foreign_datagrams"]);
    let states = n(&b["states"]);
    // Every datagram that reached the socket was read: the stranger's counted as foreign, the
    // peer's (all valid, all fresh) published. What the kernel dropped from a full queue is the
    // rest, exactly.
    assert_flood(sent, valid_sent);
    assert_eq!(foreign + states + kernel, sent + valid_sent, "{b}");
    if kernel == 0 {
        assert_eq!(foreign, sent, "{b}");
    }
    assert_eq!(drops_of(&b).total(), 0, "{b}");
    assert_eq!(b["loop_allocations"], 0, "{b}");
    // The silent second, in the midst of the flood, was noticed and recovered from (more than
    // once if the full queue also lost a tenth of a second of the peer's states).
    assert!(n(&b["state_timeouts"]) >= 1, "{b}");
    assert_eq!(n(&b["rearms"]), n(&b["failsafe_entries"]), "{b}");
    // The rate: a command every millisecond the peer spoke in the flood (while it was silent,
    // only the motors off now and then).
    let periods = flood_to - flood_from - (silent_to - silent_from);
    assert_rate(answers[DURING], periods, bridge_cpu, &b);
    assert!(n(&b["actuations"]) >= answers.iter().sum(), "{b}");
    assert_eq!(c["processes"]["controller"]["rejected_samples"], 0, "{c}");
    memory.assert_flat();
}
