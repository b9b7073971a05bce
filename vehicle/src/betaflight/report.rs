//! How a flight with Betaflight ends: its figures in the vehicle's report, or the error of a
//! Betaflight that never answered or never armed.

use std::net::SocketAddr;

use hil_loop::histogram::LatencySummary;
use serde::Serialize;
use thiserror::Error;

use super::monitor::MspView;

#[derive(Debug, Error)]
pub enum BetaflightError {
    #[error(
        "Betaflight does not answer MSP at {addr} after {waited_s:.1} s (is the SITL running? \
         scripts/betaflight-sitl.sh fly starts it): {last}"
    )]
    NotAnswering {
        addr: SocketAddr,
        waited_s: f64,
        last: String,
    },
    #[error("Betaflight still refuses to arm after {waited_s:.1} s: {flags}")]
    ArmingRefused { waited_s: f64, flags: String },
}

/// The figures of a flight with Betaflight, in the vehicle's report.
#[derive(Debug, Clone, Serialize)]
pub struct BetaflightFigures {
    pub pilot: String,
    /// Betaflight armed: its motors turned.
    pub armed: bool,
    /// The largest tilt, max(|φ|, |θ|), of the flight (deg).
    pub attitude_max_deg: f64,
    /// The hover pilot: when the body first came within 5 cm of the hover altitude (s), and the
    /// height error from then on (RMS and largest, m).
    pub takeoff_s: Option<f64>,
    pub altitude_rms_error_m: Option<f64>,
    pub altitude_max_error_m: Option<f64>,
    /// The largest horizontal distance from the start point (m), and the last one.
    pub horizontal_drift_m: f64,
    pub horizontal_final_m: f64,
    /// State packet sent → the motor packet it caused received (ns).
    pub fdm_to_motor_ns: LatencySummary,
    pub state_packets: u64,
    pub motor_packets: u64,
    pub rc_packets: u64,
    pub motor_unpaired: u64,
    /// Motor datagrams of the wrong size or with values outside 0..1.
    pub motor_refused: u64,
    /// Wall time from the vehicle's start until Betaflight allowed arming: t = 0 (s).
    pub ready_after_s: f64,
    /// When Betaflight was lost (s of the flight), if it was.
    pub controller_lost_at_s: Option<f64>,
    /// What Betaflight said over MSP.
    pub msp: MspView,
}
