//! Who moves Betaflight's sticks. Betaflight flies rates and angles, never positions: a pilot
//! is the loop around it.
//!
//! * `FILE.csv`, a stick script: rows `t,roll,pitch,throttle,yaw,aux1,aux2` (seconds, then
//!   µs in 1000..=2000), each held from its `t` until the next row's (a step, not a ramp); before
//!   the first row the sticks are centred with the throttle down and both switches low, after
//!   the last row the last one holds. `t = 0` is the moment Betaflight first allowed arming.
//! * `hover:ALT`, a companion computer: arms (AUX1 high) in ANGLE mode (AUX2 high), takes off
//!   once the motors turn, climbs to ALT metres above its start along a minimum-jerk profile and
//!   holds it and its start position, by a slow outer loop on the sticks: thrust from the
//!   height error (with the airframe's thrust curve as feedforward, as PX4's hover-thrust
//!   parameter is, and an integrator for what it gets wrong), roll and pitch angles from the
//!   horizontal error, yaw rate from the heading error. It sees the true state, as a companion
//!   computer with motion capture would.
//!
//! Both assume the stick mapping `scripts/betaflight-sitl.sh configure` sets up: linear rates
//! ([`MAX_RATE_DEG_S`] at full stick), Betaflight's default `angle_limit` (60°), `min_check`
//! (1050 µs) and `motor_idle` (5.5 %).
//!
//! ```
//! use hil_vehicle::betaflight::pilot::{Pilot, PilotSpec};
//! use hil_plant::Params;
//!
//! let spec: PilotSpec = "hover:1.5".parse().unwrap();
//! let mut pilot = Pilot::new(&spec, &Params::default(), [0.0; 12]);
//! let sticks = pilot.sticks(0.0, &[0.0; 12], false);
//! assert_eq!((sticks.aux1, sticks.aux2, sticks.throttle), (2000, 2000, 1000)); // arming
//! ```

use std::fmt;
use std::str::FromStr;

use hil_plant::{Params, state};
use hil_reference::RefSample;

use super::packets::Sticks;

/// Full stick on roll, pitch or yaw asks for this rate (deg/s) in acro (configure sets
/// `rates_type ACTUAL` with centre and maximum equal: a straight line). In ANGLE mode Betaflight
/// turns the stick into an angle target through the same curve: `angle_limit · deflection`.
pub const MAX_RATE_DEG_S: f64 = 200.0;
/// Betaflight's `angle_limit` (deg): the ANGLE-mode tilt at full roll or pitch stick.
pub const ANGLE_LIMIT_DEG: f64 = 60.0;
/// Betaflight's `min_check` (µs): the throttle is 0 below it, scaled to 2000 µs above.
pub const MIN_CHECK_US: f64 = 1050.0;
/// Betaflight's `motor_idle` (fraction of the motor range) with the PWM protocol.
pub const MOTOR_IDLE: f64 = 0.055;

/// A pilot as given on the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum PilotSpec {
    Script(StickScript),
    Hover { altitude_m: f64 },
}

/// Why a `--pilot` value is not a pilot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PilotError {
    #[error("`hover:{0}`: the altitude must be a number of metres in (0, 100]")]
    Altitude(String),
    #[error("cannot read the stick script {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("stick script {path}, line {line}: {reason}")]
    Line {
        path: String,
        line: usize,
        reason: String,
    },
}

impl FromStr for PilotSpec {
    type Err = PilotError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(alt) = s.strip_prefix("hover:") {
            return match alt.trim().parse::<f64>() {
                Ok(a) if a.is_finite() && a > 0.0 && a <= 100.0 => {
                    Ok(PilotSpec::Hover { altitude_m: a })
                }
                _ => Err(PilotError::Altitude(alt.to_owned())),
            };
        }
        let text = std::fs::read_to_string(s).map_err(|e| PilotError::Read {
            path: s.to_owned(),
            reason: e.to_string(),
        })?;
        StickScript::parse(s, &text).map(PilotSpec::Script)
    }
}

impl fmt::Display for PilotSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PilotSpec::Script(s) => write!(f, "{}", s.path),
            PilotSpec::Hover { altitude_m } => write!(f, "hover:{altitude_m}"),
        }
    }
}

/// A stick script: rows of (t, sticks), t strictly increasing.
#[derive(Debug, Clone, PartialEq)]
pub struct StickScript {
    pub path: String,
    pub rows: Vec<(f64, Sticks)>,
}

const HEADER: [&str; 7] = ["t", "roll", "pitch", "throttle", "yaw", "aux1", "aux2"];

impl StickScript {
    /// Parses the text of the script at `path` (named in every error).
    pub fn parse(path: &str, text: &str) -> Result<Self, PilotError> {
        let err = |line: usize, reason: String| PilotError::Line {
            path: path.to_owned(),
            line,
            reason,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty());
        let Some((n, header)) = lines.next() else {
            return Err(err(
                1,
                "empty: expected the header t,roll,pitch,throttle,yaw,aux1,aux2".into(),
            ));
        };
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        if cols != HEADER {
            return Err(err(
                n,
                format!("the header must be t,roll,pitch,throttle,yaw,aux1,aux2, got `{header}`"),
            ));
        }
        let mut rows: Vec<(f64, Sticks)> = Vec::new();
        for (n, line) in lines {
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            if cells.len() != HEADER.len() {
                return Err(err(
                    n,
                    format!("{} values, expected {}", cells.len(), HEADER.len()),
                ));
            }
            let t: f64 = cells[0]
                .parse()
                .map_err(|_| err(n, format!("t `{}` is not a number", cells[0])))?;
            if !(t.is_finite() && (0.0..1e7).contains(&t)) {
                return Err(err(
                    n,
                    format!("t = {} must be a finite time >= 0 s", cells[0]),
                ));
            }
            if let Some((last, _)) = rows.last().filter(|(last, _)| t <= *last) {
                return Err(err(n, format!("t = {t} does not come after {last}")));
            }
            let mut us = [0u16; 6];
            for (i, cell) in cells[1..].iter().enumerate() {
                us[i] = match cell.parse::<u16>() {
                    Ok(v) if (1000..=2000).contains(&v) => v,
                    _ => {
                        return Err(err(
                            n,
                            format!(
                                "{} `{cell}` is not a whole number of µs in 1000..=2000",
                                HEADER[i + 1]
                            ),
                        ));
                    }
                };
            }
            rows.push((
                t,
                Sticks {
                    roll: us[0],
                    pitch: us[1],
                    throttle: us[2],
                    yaw: us[3],
                    aux1: us[4],
                    aux2: us[5],
                },
            ));
        }
        if rows.is_empty() {
            return Err(err(n, "no rows after the header".into()));
        }
        Ok(Self {
            path: path.to_owned(),
            rows,
        })
    }

    /// The sticks at time `t`.
    pub fn at(&self, t: f64) -> Sticks {
        match self.rows.partition_point(|(rt, _)| *rt <= t) {
            0 => Sticks::IDLE,
            i => self.rows[i - 1].1,
        }
    }
}

/// The gains of the hover pilot's outer loop (1/s², 1/s, 1/s³), slow against Betaflight's
/// ANGLE loop (angle gain 5 /s behind its rate loop).
const KP_Z: f64 = 6.0;
const KD_Z: f64 = 4.5;
const KI_Z: f64 = 1.5;
const KP_XY: f64 = 1.2;
const KD_XY: f64 = 2.0;
const KI_XY: f64 = 0.1;
const K_YAW: f64 = 1.5;
/// The largest tilt it asks for (rad) and the integrators' limits (m/s²).
const MAX_TILT: f64 = 0.35;
const I_LIMIT: f64 = 2.0;
/// Seconds between the motors first turning and the climb (they reach idle meanwhile).
const SPIN_UP_S: f64 = 0.5;
/// Above this height the body is taken to be in the air (m): the integrators run.
const AIRBORNE_M: f64 = 0.02;

#[derive(Debug, Clone)]
struct Hover {
    altitude_m: f64,
    start: [f64; 3],
    psi0: f64,
    climb_s: f64,
    /// When the climb begins (s): set once the motors turn.
    climb_from: Option<f64>,
    i_z: f64,
    i_xy: [f64; 2],
    last_t: Option<f64>,
    /// Thrust per motor value squared (N): 4·b·Ω_max².
    thrust_full: f64,
    mass: f64,
    g: f64,
    setpoint: RefSample,
}

#[derive(Debug, Clone)]
enum Kind {
    Script(StickScript),
    Hover(Box<Hover>),
}

/// A pilot flying: [`Pilot::sticks`] at the RC rate.
#[derive(Debug, Clone)]
pub struct Pilot {
    kind: Kind,
    start: [f64; 3],
}

/// Minimum-jerk position, velocity and acceleration from 0 to 1 over `s` in [0, 1], per unit
/// of time `T` (velocity ×1/T, acceleration ×1/T²).
fn min_jerk(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
    let v = 30.0 * s * s * (1.0 - s) * (1.0 - s);
    let a = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s);
    (p, v, a)
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// A stick position (µs) for `fraction` of full deflection, -1..1.
fn stick(fraction: f64) -> u16 {
    (1500.0 + 500.0 * fraction.clamp(-1.0, 1.0)).round() as u16
}

impl Pilot {
    /// A pilot for the airframe `params` whose body starts at `initial`.
    pub fn new(spec: &PilotSpec, params: &Params, initial: [f64; 12]) -> Self {
        let start = [initial[state::X], initial[state::Y], initial[state::Z]];
        let kind = match spec {
            PilotSpec::Script(s) => Kind::Script(s.clone()),
            PilotSpec::Hover { altitude_m } => Kind::Hover(Box::new(Hover {
                altitude_m: *altitude_m,
                start,
                psi0: initial[state::PSI],
                climb_s: (2.5 * altitude_m).max(2.5),
                climb_from: None,
                i_z: 0.0,
                i_xy: [0.0; 2],
                last_t: None,
                thrust_full: 4.0 * params.b * params.omega_max * params.omega_max,
                mass: params.m,
                g: params.g,
                setpoint: RefSample {
                    p: start,
                    psi: initial[state::PSI],
                    ..RefSample::default()
                },
            })),
        };
        Self { kind, start }
    }

    /// The hover altitude it holds (m above its start), if it is the hover pilot.
    pub fn hover_altitude(&self) -> Option<f64> {
        match &self.kind {
            Kind::Hover(h) => Some(h.altitude_m),
            Kind::Script(_) => None,
        }
    }

    /// Where it wants the body now, for the run log's reference columns: the hover pilot's
    /// setpoint; a script's start point.
    pub fn setpoint(&self) -> RefSample {
        match &self.kind {
            Kind::Hover(h) => h.setpoint,
            Kind::Script(_) => RefSample {
                p: self.start,
                ..RefSample::default()
            },
        }
    }

    /// When the climb ended, the hover pilot's setpoint holding ALT from then on (s).
    pub fn climb_done_at(&self) -> Option<f64> {
        match &self.kind {
            Kind::Hover(h) => h.climb_from.map(|t| t + h.climb_s),
            Kind::Script(_) => None,
        }
    }

    /// The sticks at time `t` for the body in state `x`; `motors_on`: Betaflight's motors turn
    /// (it armed). Allocation-free.
    pub fn sticks(&mut self, t: f64, x: &[f64; 12], motors_on: bool) -> Sticks {
        match &mut self.kind {
            Kind::Script(s) => s.at(t),
            Kind::Hover(h) => h.sticks(t, x, motors_on),
        }
    }
}

impl Hover {
    fn sticks(&mut self, t: f64, x: &[f64; 12], motors_on: bool) -> Sticks {
        use state::*;
        let dt = self.last_t.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t = Some(t);
        let arming = Sticks {
            aux1: 2000,
            aux2: 2000,
            ..Sticks::IDLE
        };
        if self.climb_from.is_none() {
            if !motors_on {
                return arming;
            }
            self.climb_from = Some(t + SPIN_UP_S);
        }
        let from = self.climb_from.unwrap_or(t);
        if t < from {
            return arming;
        }
        let (s, ds, dds) = min_jerk((t - from) / self.climb_s);
        let (z_ref, vz_ref, az_ref) = (
            self.start[2] + self.altitude_m * s,
            self.altitude_m * ds / self.climb_s,
            self.altitude_m * dds / (self.climb_s * self.climb_s),
        );
        self.setpoint = RefSample {
            p: [self.start[0], self.start[1], z_ref],
            v: [0.0, 0.0, vz_ref],
            a: [0.0, 0.0, az_ref],
            psi: self.psi0,
            ..RefSample::default()
        };
        let airborne = x[Z] - self.start[2] > AIRBORNE_M;
        // Height: the vertical acceleration wanted, then the thrust for it at this tilt.
        let ez = z_ref - x[Z];
        if airborne {
            self.i_z = (self.i_z + KI_Z * ez * dt).clamp(-I_LIMIT, I_LIMIT);
        }
        let az = az_ref + KP_Z * ez + KD_Z * (vz_ref - x[VZ]) + self.i_z;
        let tilt = (x[PHI].cos() * x[THETA].cos()).max(0.5);
        let thrust = (self.mass * (self.g + az) / tilt).clamp(0.0, self.thrust_full);
        // All four motors at value m give 4·b·(m·Ω_max)² of thrust; Betaflight puts a throttle
        // of τ at idle + (1 − idle)·τ, and τ is the stick above min_check over the rest.
        let motor = (thrust / self.thrust_full).sqrt();
        let throttle = ((motor - MOTOR_IDLE) / (1.0 - MOTOR_IDLE)).clamp(0.0, 1.0);
        let throttle_us = (MIN_CHECK_US + throttle * (2000.0 - MIN_CHECK_US)).round() as u16;
        // Position: a horizontal acceleration, as tilts in the body's heading.
        let e = [self.start[0] - x[X], self.start[1] - x[Y]];
        if airborne {
            for (i, ei) in e.iter().enumerate() {
                self.i_xy[i] = (self.i_xy[i] + KI_XY * ei * dt).clamp(-I_LIMIT, I_LIMIT);
            }
        }
        let mut a = [
            KP_XY * e[0] - KD_XY * x[VX] + self.i_xy[0],
            KP_XY * e[1] - KD_XY * x[VY] + self.i_xy[1],
        ];
        if !airborne {
            // On the ground the feet hold: tilting would only tip it over at lift-off.
            a = [0.0; 2];
        }
        let (spsi, cpsi) = x[PSI].sin_cos();
        let forward = cpsi * a[0] + spsi * a[1];
        let left = -spsi * a[0] + cpsi * a[1];
        // θ > 0 (nose down) accelerates forward; φ > 0 (right side down) accelerates right,
        // toward −y: Betaflight's pitch and roll, whose ANGLE targets are angle_limit · stick.
        let theta = forward.atan2(self.g).clamp(-MAX_TILT, MAX_TILT);
        let phi = (-left).atan2(self.g).clamp(-MAX_TILT, MAX_TILT);
        // Yaw: a rate toward the start heading; the stick to the right turns the nose right,
        // which is ψ decreasing.
        let yaw_rate = K_YAW * wrap(self.psi0 - x[PSI]);
        Sticks {
            roll: stick(phi.to_degrees() / ANGLE_LIMIT_DEG),
            pitch: stick(theta.to_degrees() / ANGLE_LIMIT_DEG),
            throttle: throttle_us,
            yaw: stick(-yaw_rate.to_degrees() / MAX_RATE_DEG_S),
            aux1: 2000,
            aux2: 2000,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "t,roll,pitch,throttle,yaw,aux1,aux2\n0,1500,1500,1000,1500,2000,2000\n\
                        1.5,1600,1500,1700,1500,2000,2000\n";

    #[test]
    fn a_stick_script_holds_each_row_until_the_next() {
        let s = StickScript::parse("s.csv", GOOD).unwrap();
        assert_eq!(s.at(-1.0), Sticks::IDLE);
        assert_eq!(s.at(0.0).aux1, 2000);
        assert_eq!(s.at(1.49).roll, 1500);
        assert_eq!(s.at(1.5).roll, 1600);
        assert_eq!(s.at(100.0).throttle, 1700);
    }

    #[test]
    fn a_bad_stick_script_names_its_line_and_what_is_wrong() {
        let bad = |text: &str| StickScript::parse("s.csv", text).unwrap_err().to_string();
        assert!(bad("").contains("header"));
        assert!(bad("t,roll\n").contains("header"));
        assert!(bad("t,roll,pitch,throttle,yaw,aux1,aux2\n").contains("no rows"));
        let e = bad("t,roll,pitch,throttle,yaw,aux1,aux2\n0,1500,1500,1000,1500,1000\n");
        assert!(e.contains("line 2") && e.contains("6 values"), "{e}");
        let e = bad("t,roll,pitch,throttle,yaw,aux1,aux2\n0,1500,1500,999,1500,1000,1000\n");
        assert!(e.contains("throttle") && e.contains("999"), "{e}");
        let e = bad("t,roll,pitch,throttle,yaw,aux1,aux2\nx,1500,1500,1000,1500,1000,1000\n");
        assert!(e.contains("not a number"), "{e}");
        let e = bad(
            "t,roll,pitch,throttle,yaw,aux1,aux2\n1,1500,1500,1000,1500,1000,1000\n\
             1,1500,1500,1000,1500,1000,1000\n",
        );
        assert!(
            e.contains("line 3") && e.contains("does not come after"),
            "{e}"
        );
        for t in ["-1", "nan", "inf"] {
            let e = bad(&format!(
                "t,roll,pitch,throttle,yaw,aux1,aux2\n{t},1500,1500,1000,1500,1000,1000\n"
            ));
            assert!(e.contains("finite time"), "{e}");
        }
    }

    #[test]
    fn a_hover_altitude_must_be_a_sensible_number() {
        assert_eq!(
            "hover:2".parse::<PilotSpec>(),
            Ok(PilotSpec::Hover { altitude_m: 2.0 })
        );
        for bad in [
            "hover:",
            "hover:x",
            "hover:0",
            "hover:-1",
            "hover:nan",
            "hover:1e9",
        ] {
            assert!(
                matches!(bad.parse::<PilotSpec>(), Err(PilotError::Altitude(_))),
                "{bad}"
            );
        }
        assert!(matches!(
            "/no/such/script.csv".parse::<PilotSpec>(),
            Err(PilotError::Read { .. })
        ));
    }

    #[test]
    fn the_hover_pilot_arms_then_climbs_once_the_motors_turn() {
        let params = Params::default();
        let mut p = Pilot::new(&PilotSpec::Hover { altitude_m: 1.0 }, &params, [0.0; 12]);
        let s = p.sticks(0.0, &[0.0; 12], false);
        assert_eq!((s.throttle, s.aux1, s.aux2), (1000, 2000, 2000));
        // Motors turn at 1 s: the climb starts half a second later.
        assert_eq!(p.sticks(1.0, &[0.0; 12], true).throttle, 1000);
        assert_eq!(p.climb_done_at(), Some(1.5 + 2.5));
        let s = p.sticks(2.0, &[0.0; 12], true);
        assert!(s.throttle > 1500, "{s:?}");
        // Once there and still, it asks for about the hover thrust: Ω = Ω_max/√2, motor value
        // 0.707, and the sticks stay centred.
        let mut x = [0.0; 12];
        x[state::Z] = 1.0;
        let s = p.sticks(10.0, &x, true);
        let hover_us = MIN_CHECK_US
            + (2000.0 - MIN_CHECK_US) * (0.5f64.sqrt() - MOTOR_IDLE) / (1.0 - MOTOR_IDLE);
        assert!(
            (f64::from(s.throttle) - hover_us).abs() <= 2.0,
            "{s:?} vs {hover_us}"
        );
        assert_eq!((s.roll, s.pitch, s.yaw), (1500, 1500, 1500));
        assert_eq!(p.setpoint().p, [0.0, 0.0, 1.0]);
    }

    #[test]
    fn the_hover_pilot_leans_toward_its_start_point() {
        // Each case with a pilot of its own, its integrators empty, airborne at 1 m.
        let off = |i: usize, v: f64| {
            let mut p = Pilot::new(
                &PilotSpec::Hover { altitude_m: 1.0 },
                &Params::default(),
                [0.0; 12],
            );
            p.sticks(0.0, &[0.0; 12], true);
            let mut x = [0.0; 12];
            x[state::Z] = 1.0;
            x[i] = v;
            p.sticks(10.0, &x, true)
        };
        // Right of the start (−y is right, seen from the body at ψ = 0): it must move left,
        // a roll to the left, roll stick below centre.
        let s = off(state::Y, -0.5);
        assert!(s.roll < 1500 && s.pitch == 1500, "{s:?}");
        // Ahead of it (+x): pitch back, nose up, stick below centre.
        let s = off(state::X, 0.5);
        assert!(s.pitch < 1500 && s.roll == 1500, "{s:?}");
        // Turned left (ψ > 0): yaw right, stick above centre.
        let s = off(state::PSI, 0.2);
        assert!(s.yaw > 1500, "{s:?}");
    }
}
