//! A thread that watches Betaflight over MSP, ten times a second, off the real-time loop: is it
//! up, may it arm and why not, is it armed, and what it believes (attitude, accelerometer,
//! barometric altitude) against the body the loop flies. The loop and this thread share only
//! atomics: the loop stores the body's attitude and height each step and reads the flags.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::msp::{self, Client, MspError, Status};

/// How often the thread asks.
pub const POLL_EVERY: Duration = Duration::from_millis(100);
/// Betaflight's accelerometer reading of 1 g in the SITL (sitl.c `ACC_SCALE`, "FC 1G = 256").
pub const ACC_1G: f64 = 256.0;

#[derive(Debug, Default)]
struct AtomicF64(AtomicU64);

impl AtomicF64 {
    fn store(&self, v: f64) {
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }
    fn load(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// What the loop and the thread share.
#[derive(Debug, Default)]
pub struct Shared {
    // The loop's, each step: the body now.
    phi: AtomicF64,
    theta: AtomicF64,
    psi: AtomicF64,
    z: AtomicF64,
    on_ground: AtomicBool,
    /// The loop has started the flight (t ≥ 0): only then are comparisons made.
    flying: AtomicBool,
    // The thread's.
    answered: AtomicBool,
    status_seen: AtomicBool,
    arming_disabled: AtomicU32,
    pid_cycle_us: AtomicU32,
    armed: AtomicBool,
    stop: AtomicBool,
}

impl Shared {
    /// The loop's side: the body's attitude and height now (relaxed stores, no lock).
    #[inline]
    pub fn publish(&self, phi: f64, theta: f64, psi: f64, z: f64, on_ground: bool) {
        self.phi.store(phi);
        self.theta.store(theta);
        self.psi.store(psi);
        self.z.store(z);
        self.on_ground.store(on_ground, Ordering::Relaxed);
    }

    pub fn set_flying(&self) {
        self.flying.store(true, Ordering::Relaxed);
    }

    /// Betaflight has answered MSP: its init is done, its sensors exist.
    pub fn answered(&self) -> bool {
        self.answered.load(Ordering::Acquire)
    }

    /// The arming-disable flags of the newest status, if one came.
    pub fn arming_disabled(&self) -> Option<u32> {
        self.status_seen
            .load(Ordering::Acquire)
            .then(|| self.arming_disabled.load(Ordering::Relaxed))
    }

    pub fn armed(&self) -> bool {
        self.armed.load(Ordering::Relaxed)
    }

    /// The PID task's period in the newest status (µs; 0 while it has never run).
    pub fn pid_cycle_us(&self) -> u32 {
        self.pid_cycle_us.load(Ordering::Relaxed)
    }
}

/// What the thread saw, for the report.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MspView {
    /// Rounds of questions answered.
    pub answers: u64,
    /// Rounds that failed once it had answered (a closed connection, a timeout), and the last
    /// reason of any failure (also while it was starting).
    pub failures: u64,
    pub last_failure: Option<String>,
    /// Its PID loop's period during the flight, as its own scheduler measured it (µs): the
    /// mean and the largest of the samples.
    pub pid_cycle_mean_us: f64,
    pub pid_cycle_max_us: u16,
    /// Betaflight said it was armed, in ANGLE mode, at some time during the flight.
    pub armed_seen: bool,
    pub angle_mode_seen: bool,
    /// The arming-disable flags of its last status (`none` when it could arm).
    pub arming_disabled_last: String,
    /// During the flight: the largest difference between its attitude and the body's, roll,
    /// pitch, yaw (deg), against the body's attitude from the question to the answer (it
    /// answers from a state it had in between). Its roll is φ, its pitch θ (nose down
    /// positive), its heading −ψ.
    pub attitude_max_error_deg: [f64; 3],
    /// The lowest and highest roll and pitch it reported during the flight (deg): its own
    /// frame's signs.
    pub roll_range_deg: Option<[f64; 2]>,
    pub pitch_range_deg: Option<[f64; 2]>,
    /// The body's lowest and highest roll φ (deg) at the moments it was asked and answered:
    /// the range its roll is to be compared with, from the loop's own state (a log that
    /// dropped rows under load can miss a peak that Betaflight saw).
    pub body_roll_range_deg: Option<[f64; 2]>,
    /// Its accelerometer on the ground, in g (forward, left, up), the last reading there.
    pub acc_on_ground_g: Option<[f64; 3]>,
    /// Its accelerometer in the air, the last reading there (in g).
    pub acc_in_air_g: Option<[f64; 3]>,
    /// Its estimated altitude against the body's height during the flight: the median and the
    /// largest difference (m); and the number of comparisons made.
    pub baro_altitude_median_error_m: Option<f64>,
    pub baro_altitude_max_error_m: Option<f64>,
    pub compared: u64,
}

pub struct Monitor {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<MspView>>,
}

fn angle_error(a_deg: f64, b_deg: f64) -> f64 {
    (a_deg - b_deg + 180.0).rem_euclid(360.0) - 180.0
}

/// How far the angle `v` lies outside the arc from `a` to `b` (deg; 0 inside it).
fn outside(v: f64, a: f64, b: f64) -> f64 {
    let span = angle_error(b, a);
    let from_a = angle_error(v, a);
    if (span >= 0.0 && (0.0..=span).contains(&from_a))
        || (span < 0.0 && (span..=0.0).contains(&from_a))
    {
        0.0
    } else {
        from_a.abs().min(angle_error(v, b).abs())
    }
}

impl Monitor {
    /// Starts watching the Betaflight whose MSP is at `addr`; reconnects after a failure.
    pub fn spawn(addr: SocketAddr) -> Self {
        let shared = Arc::new(Shared::default());
        let s = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name("vehicle-msp".into())
            .spawn(move || watch(addr, &s))
            .ok();
        Self { shared, handle }
    }

    pub fn shared(&self) -> &Shared {
        &self.shared
    }

    /// Stops the thread: what it saw (empty if it was stopped before).
    pub fn finish(&mut self) -> MspView {
        self.shared.stop.store(true, Ordering::Release);
        self.handle
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Monitor {
    fn drop(&mut self) {
        self.finish();
    }
}

fn watch(addr: SocketAddr, s: &Shared) -> MspView {
    let mut view = MspView {
        arming_disabled_last: "unknown (no status yet)".into(),
        ..MspView::default()
    };
    let mut baro_errors = Vec::new();
    let mut client: Option<Client> = None;
    let mut next = Instant::now();
    while !s.stop.load(Ordering::Acquire) {
        let now = Instant::now();
        if now < next {
            std::thread::sleep((next - now).min(Duration::from_millis(20)));
            continue;
        }
        next = now + POLL_EVERY;
        if client.is_none() {
            match Client::connect(addr, Duration::from_millis(200)) {
                Ok(c) => client = Some(c),
                Err(e) => {
                    fail(&mut view, &e);
                    continue;
                }
            }
        }
        let Some(c) = client.as_mut() else { continue };
        match ask(c, s, &mut view, &mut baro_errors) {
            Ok(()) => {
                view.answers += 1;
                s.answered.store(true, Ordering::Release);
            }
            Err(e) => {
                fail(&mut view, &e);
                client = None;
            }
        }
    }
    baro_errors.sort_by(f64::total_cmp);
    view.baro_altitude_median_error_m = baro_errors.get(baro_errors.len() / 2).copied();
    view.baro_altitude_max_error_m = baro_errors.last().copied();
    view
}

fn fail(view: &mut MspView, e: &MspError) {
    if view.answers > 0 {
        view.failures += 1;
    }
    view.last_failure = Some(e.to_string());
}

fn ask(
    c: &mut Client,
    s: &Shared,
    view: &mut MspView,
    baro_errors: &mut Vec<f64>,
) -> Result<(), MspError> {
    // The body when we ask and when the answers are in: Betaflight answers from a state it had
    // in between, so its attitude is compared with that interval.
    let body = || {
        [
            s.phi.load().to_degrees(),
            s.theta.load().to_degrees(),
            -s.psi.load().to_degrees(),
        ]
    };
    let before = body();
    let a = c.ask(
        &[
            msp::MSP_STATUS_EX,
            msp::MSP_ATTITUDE,
            msp::MSP_RAW_IMU,
            msp::MSP_ALTITUDE,
        ],
        Duration::from_millis(500),
    )?;
    let after = body();
    let z = s.z.load();
    let on_ground = s.on_ground.load(Ordering::Relaxed);
    let flying = s.flying.load(Ordering::Relaxed);
    if let Some(st) = Status::parse(&a[0]) {
        s.arming_disabled
            .store(st.arming_disabled, Ordering::Relaxed);
        s.pid_cycle_us
            .store(u32::from(st.pid_cycle_us), Ordering::Relaxed);
        s.armed.store(st.armed(), Ordering::Relaxed);
        s.status_seen.store(true, Ordering::Release);
        view.arming_disabled_last = msp::arming_disable_names(st.arming_disabled);
        if flying {
            view.armed_seen |= st.armed();
            view.angle_mode_seen |= st.angle_mode();
            let n = view.compared as f64;
            view.pid_cycle_mean_us =
                (view.pid_cycle_mean_us * n + f64::from(st.pid_cycle_us)) / (n + 1.0);
            view.pid_cycle_max_us = view.pid_cycle_max_us.max(st.pid_cycle_us);
        }
    }
    if !flying {
        return Ok(());
    }
    view.compared += 1;
    if let Some(bf) = msp::parse_attitude(&a[1]) {
        for i in 0..3 {
            let e = outside(bf[i], before[i], after[i]);
            view.attitude_max_error_deg[i] = view.attitude_max_error_deg[i].max(e);
        }
        let widen =
            |r: Option<[f64; 2]>, v: f64| Some(r.map_or([v, v], |[lo, hi]| [lo.min(v), hi.max(v)]));
        view.roll_range_deg = widen(view.roll_range_deg, bf[0]);
        view.pitch_range_deg = widen(view.pitch_range_deg, bf[1]);
        view.body_roll_range_deg = widen(view.body_roll_range_deg, before[0]);
        view.body_roll_range_deg = widen(view.body_roll_range_deg, after[0]);
    }
    if let Some((acc, _gyro)) = msp::parse_raw_imu(&a[2]) {
        let g = acc.map(|v| f64::from(v) / ACC_1G);
        if on_ground {
            view.acc_on_ground_g = Some(g);
        } else {
            view.acc_in_air_g = Some(g);
        }
    }
    if let Some(alt) = msp::parse_altitude(&a[3]) {
        baro_errors.push((alt - z).abs());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_angle_inside_the_arc_is_no_error_and_one_outside_is_its_distance() {
        assert_eq!(outside(5.0, 0.0, 10.0), 0.0);
        assert_eq!(outside(5.0, 10.0, 0.0), 0.0);
        assert_eq!(outside(12.0, 0.0, 10.0), 2.0);
        assert_eq!(outside(-3.0, 0.0, 10.0), 3.0);
        // Across ±180°.
        assert_eq!(outside(-179.0, 170.0, -175.0), 0.0);
        assert!((outside(0.0, 359.0, 359.0) - 1.0).abs() < 1e-9);
    }
}
