//! What `hil vehicle` is run with, whichever peer flies the body.

use std::net::SocketAddr;
use std::time::Duration;

use hil_bridge::codec::Protocol;
use hil_bridge::frames::Origin;
use hil_loop::pacer::WaitStrategy;
use hil_loop::sync::SyncMode;
use hil_plant::body::BodyOptions;
use hil_plant::node::LogOptions;
use hil_record::recording::Recording;

use crate::betaflight::options::BetaflightOptions;

#[derive(Debug, Clone)]
pub struct VehicleOptions {
    pub link: String,
    pub bind: Option<SocketAddr>,
    pub protocol: Protocol,
    pub sync: SyncMode,
    pub wait: WaitStrategy,
    /// The body, its reference and rates, and the law flying it (Betaflight: its rates and
    /// disturbances only; it starts at the origin, on the ground).
    pub body: BodyOptions,
    pub origin: Origin,
    /// MAVLink: send ODOMETRY instead of HIL_STATE_QUATERNION.
    pub odometry: bool,
    pub log: Option<LogOptions>,
    /// How long to wait for the bridge's first command, and for each one in lockstep.
    pub peer_timeout: Duration,
    /// Put the round-trip histogram whole into the report (for `hil bench`).
    pub export_histograms: bool,
    /// Real-time setup of the loop thread (free: the vehicle paces itself).
    pub rt: hil_loop::rt::RtRequest,
    /// The MCAP file and the live view, opened by the caller before the flight.
    pub recording: Option<Recording>,
    /// Betaflight's SITL is the peer (`--protocol betaflight`): `protocol` is not used.
    pub betaflight: Option<BetaflightOptions>,
}
