//! What crosses the bridge, in the model's own terms: the vehicle state the peer reported (our
//! state vector, z up) and the actuator command sent back. The codecs translate these to and
//! from a wire protocol's frames (MAVLink NED/FRD, ArduPilot JSON), so nothing else in the bridge
//! knows any protocol.

/// One vehicle state received from the peer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The peer's time stamp of this state (µs).
    pub time_usec: u64,
    /// `[x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]` in the model's frame: z up,
    /// body x toward rotor 1, y toward rotor 4; SI units.
    pub state: [f64; 12],
}

/// One actuator command to send to the peer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// The time stamp of the state this command answers (µs), as the peer gave it.
    pub time_usec: u64,
    /// Rotor speeds of rotors 1–4 (rad/s), already within [0, omega_max].
    pub omega: [f64; 4],
    /// The rotor limit the command is normalised by: control = omega / omega_max.
    pub omega_max: f64,
    /// Motors may turn. When false every control is 0 (MAVLink) or PWM 1000 (ArduPilot).
    pub armed: bool,
    /// Lockstep: exactly one command per state.
    pub lockstep: bool,
}

/// Why a frame or a line from the wire was dropped. Counted per reason, never forwarded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Drop {
    /// Not a frame of the protocol at all (bad magic, bad length, not JSON, garbage bytes).
    Malformed,
    /// A MAVLink frame whose checksum does not match.
    BadCrc,
    /// A frame from another system id than the peer's.
    OtherSystem,
    /// A well-formed message the bridge does not use (for example a HEARTBEAT, or a PARAM_*).
    Unused,
    /// A state with a non-finite or out-of-range value.
    BadValue,
    /// A state whose time stamp does not advance past the last one.
    StaleTime,
    /// A command answering a time the receiving simulator has not reached: it is for another
    /// session of it (the motors-off a bridge resends while its vehicle is away carry the time
    /// of the vehicle that died; a restarted one starts again at 0).
    FutureTime,
    /// A line or frame longer than the codec accepts.
    TooLong,
}

/// Counts of everything a decoder dropped, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DropCounts {
    pub malformed: u64,
    pub bad_crc: u64,
    pub other_system: u64,
    pub unused: u64,
    pub bad_value: u64,
    pub stale_time: u64,
    pub future_time: u64,
    pub too_long: u64,
    /// Bytes skipped while looking for the start of a frame.
    pub bytes_skipped: u64,
}

impl DropCounts {
    pub fn count(&mut self, why: Drop) {
        match why {
            Drop::Malformed => self.malformed += 1,
            Drop::BadCrc => self.bad_crc += 1,
            Drop::OtherSystem => self.other_system += 1,
            Drop::Unused => self.unused += 1,
            Drop::BadValue => self.bad_value += 1,
            Drop::StaleTime => self.stale_time += 1,
            Drop::FutureTime => self.future_time += 1,
            Drop::TooLong => self.too_long += 1,
        }
    }

    pub fn total(&self) -> u64 {
        self.malformed
            + self.bad_crc
            + self.other_system
            + self.unused
            + self.bad_value
            + self.stale_time
            + self.future_time
            + self.too_long
    }
}

/// Beyond these a state is not a quadrotor: refused as [`Drop::BadValue`].
pub const MAX_ABS_POSITION: f64 = 1e4;
pub const MAX_ABS_VELOCITY: f64 = 1e3;
pub const MAX_ABS_RATE: f64 = 1e3;

/// Whether every value of `state` is finite and physical.
pub fn plausible(state: &[f64; 12]) -> bool {
    state.iter().enumerate().all(|(i, v)| {
        v.is_finite()
            && match i {
                0..=2 => v.abs() <= MAX_ABS_POSITION,
                3..=5 => v.abs() <= MAX_ABS_VELOCITY,
                9..=11 => v.abs() <= MAX_ABS_RATE,
                _ => true,
            }
    })
}
