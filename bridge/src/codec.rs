//! The two protocols behind one face, for each side of the wire: the bridge (the flight
//! controller's side) and the vehicle (the simulator's side).

use std::str::FromStr;

use thiserror::Error;

use crate::ardupilot_json::{ApJsonBridge, ApJsonPhysics};
use crate::frames::Origin;
use crate::mavlink_codec::{BridgeConfig, MavlinkBridge, MavlinkVehicle, VehicleConfig};
use crate::observation::{Actuation, DropCounts, Observation};

/// `--protocol`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// PX4-style HIL over MAVLink v2: HIL_ACTUATOR_CONTROLS out, HIL_STATE_QUATERNION or
    /// ODOMETRY in.
    Mavlink,
    /// ArduPilot's SITL JSON interface: 40-byte servo packets out, JSON state lines in.
    ArdupilotJson,
}

#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown protocol `{0}`: expected mavlink or ardupilot-json")]
pub struct UnknownProtocol(pub String);

impl FromStr for Protocol {
    type Err = UnknownProtocol;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "mavlink" => Ok(Self::Mavlink),
            "ardupilot-json" => Ok(Self::ArdupilotJson),
            other => Err(UnknownProtocol(other.to_owned())),
        }
    }
}

impl Protocol {
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Mavlink => "mavlink",
            Protocol::ArdupilotJson => "ardupilot-json",
        }
    }
}

/// The bridge's codec.
pub enum BridgeCodec {
    // Boxed: the MAVLink parser's buffers are large and built once, off the hot path.
    Mavlink(Box<MavlinkBridge>),
    ArdupilotJson(ApJsonBridge),
}

impl BridgeCodec {
    pub fn new(protocol: Protocol, peer_sysid: Option<u8>, origin: Origin, rate_hz: f64) -> Self {
        match protocol {
            Protocol::Mavlink => BridgeCodec::Mavlink(Box::new(MavlinkBridge::new(BridgeConfig {
                peer_sysid,
                origin,
                ..BridgeConfig::default()
            }))),
            Protocol::ArdupilotJson => BridgeCodec::ArdupilotJson(ApJsonBridge::new(
                rate_hz.round().clamp(1.0, 65535.0) as u16,
            )),
        }
    }

    /// Encodes `a` into `out` (cleared first).
    pub fn actuation(&mut self, a: &Actuation, out: &mut Vec<u8>) {
        out.clear();
        match self {
            BridgeCodec::Mavlink(m) => m.encode_actuation(a, out),
            BridgeCodec::ArdupilotJson(j) => out.extend_from_slice(&j.encode_servos(a)),
        }
    }

    /// What starts the peer: ArduPilot's physics waits for a first servo packet (PWM 1000);
    /// a MAVLink simulator sends first. Empty `out` means nothing to send.
    pub fn start(&mut self, out: &mut Vec<u8>) {
        out.clear();
        if let BridgeCodec::ArdupilotJson(j) = self {
            out.extend_from_slice(&j.encode_idle());
        }
    }

    /// The 1 Hz heartbeat (MAVLink only; empty otherwise).
    pub fn heartbeat(&mut self, armed: bool, out: &mut Vec<u8>) {
        out.clear();
        if let BridgeCodec::Mavlink(m) = self {
            m.encode_heartbeat(armed, out);
        }
    }

    pub fn feed(&mut self, bytes: &[u8], on_state: &mut dyn FnMut(Observation)) {
        match self {
            BridgeCodec::Mavlink(m) => m.feed(bytes, on_state),
            BridgeCodec::ArdupilotJson(j) => j.feed(bytes, on_state),
        }
    }

    /// After the vehicle went silent: take its next time stamp as the start of a new clock.
    pub fn restart_clock(&mut self) {
        match self {
            BridgeCodec::Mavlink(m) => m.restart_clock(),
            BridgeCodec::ArdupilotJson(j) => j.restart_clock(),
        }
    }

    /// The end of one datagram of a datagram link: nothing it left incomplete waits for the next
    /// one (see [`MavlinkBridge::end_datagram`], [`ApJsonBridge::end_datagram`]).
    pub fn end_datagram(&mut self, on_state: &mut dyn FnMut(Observation)) {
        match self {
            BridgeCodec::Mavlink(m) => m.end_datagram(on_state),
            BridgeCodec::ArdupilotJson(j) => j.end_datagram(on_state),
        }
    }

    pub fn drops(&self) -> DropCounts {
        match self {
            BridgeCodec::Mavlink(m) => *m.drops(),
            BridgeCodec::ArdupilotJson(j) => *j.drops(),
        }
    }
}

/// What the vehicle received: rotor speeds, armed or not, and the time stamp they answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    /// The state time stamp this answers (µs); `None` where the protocol does not carry it
    /// (ArduPilot's servo packets carry a frame count instead).
    pub time_usec: Option<u64>,
    pub frame_count: Option<u32>,
    pub omega: [f64; 4],
    pub armed: bool,
}

/// The vehicle's codec.
pub enum VehicleCodec {
    Mavlink(Box<MavlinkVehicle>),
    ArdupilotJson(ApJsonPhysics),
}

impl VehicleCodec {
    pub fn new(protocol: Protocol, origin: Origin, odometry: bool) -> Self {
        match protocol {
            Protocol::Mavlink => {
                VehicleCodec::Mavlink(Box::new(MavlinkVehicle::new(VehicleConfig {
                    origin,
                    odometry,
                    ..VehicleConfig::default()
                })))
            }
            Protocol::ArdupilotJson => VehicleCodec::ArdupilotJson(ApJsonPhysics::new()),
        }
    }

    /// One state message into `out` (cleared first). `accel_body_frd` is the specific force,
    /// used by ArduPilot's JSON (its IMU).
    pub fn state(
        &mut self,
        time_usec: u64,
        state: &[f64; 12],
        accel_body_frd: [f64; 3],
        out: &mut Vec<u8>,
    ) {
        out.clear();
        match self {
            VehicleCodec::Mavlink(m) => m.encode_state(time_usec, state, out),
            VehicleCodec::ArdupilotJson(j) => {
                j.encode_state(time_usec as f64 / 1e6, state, accel_body_frd, out)
            }
        }
    }

    /// The vehicle's time now (µs): commands answering a later time are for another session of
    /// it, and dropped (ArduPilot's servo packets carry no time: nothing to check there).
    pub fn set_clock(&mut self, now_usec: u64) {
        if let VehicleCodec::Mavlink(m) = self {
            m.set_clock(now_usec);
        }
    }

    pub fn feed(&mut self, bytes: &[u8], omega_max: f64, on_cmd: &mut dyn FnMut(Received)) {
        match self {
            VehicleCodec::Mavlink(m) => m.feed(bytes, &mut |f| {
                on_cmd(Received {
                    time_usec: Some(f.time_usec),
                    frame_count: None,
                    omega: f.omega(omega_max),
                    armed: f.armed(),
                })
            }),
            VehicleCodec::ArdupilotJson(j) => {
                if let Some(p) = j.feed_servos(bytes) {
                    let omega = p.omega(omega_max);
                    on_cmd(Received {
                        time_usec: None,
                        frame_count: Some(p.frame_count),
                        armed: omega.iter().any(|w| *w > 0.0),
                        omega,
                    })
                }
            }
        }
    }

    pub fn drops(&self) -> DropCounts {
        match self {
            VehicleCodec::Mavlink(m) => *m.drops(),
            VehicleCodec::ArdupilotJson(j) => *j.drops(),
        }
    }
}
