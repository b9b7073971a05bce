//! PX4-style hardware-in-the-loop over MAVLink v2 (dialect common), both ends of the link.
//!
//! * [`MavlinkBridge`] plays the flight controller: it sends HIL_ACTUATOR_CONTROLS (#93) and
//!   HEARTBEAT (#0), and turns the peer's HIL_STATE_QUATERNION (#115) or ODOMETRY (#331) into
//!   model-frame [`Observation`]s.
//! * [`MavlinkVehicle`] plays the simulator: it sends HIL_STATE_QUATERNION (or ODOMETRY) from a
//!   model state and turns HIL_ACTUATOR_CONTROLS into [`ActuatorFrame`]s.
//!
//! Both ends do no I/O. `feed` takes a UDP datagram or the next chunk of a serial byte stream;
//! partial frames wait in a fixed 2 KiB buffer for the rest. The framing is done here rather than
//! by the mavlink crate's readers so that every byte and every frame is accounted for in
//! [`DropCounts`], and so that a bad candidate frame costs only its start byte: the scan resumes
//! right after a rejected 0xFD, so a fake magic in garbage cannot swallow a real frame behind it.
//!
//! Frames are parsed from the buffer and serialised on the stack; nothing allocates per message
//! except `out` growing when its capacity is too small (reuse it to avoid that).
//!
//! Conventions (model z up vs NED/FRD) are in [`crate::frames`].

use mavlink::dialects::common::{
    HEARTBEAT_DATA, HIL_ACTUATOR_CONTROLS_DATA, HIL_STATE_QUATERNION_DATA,
    HilActuatorControlsFlags, MavAutopilot, MavFrame, MavMessage, MavModeFlag, MavState, MavType,
    ODOMETRY_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, MessageData};

use crate::frames::{
    NedState, Origin, euler_from_quat, model_from_ned, ned_from_model, quat_from_euler,
    rotate_frd_to_ned, rotate_ned_to_frd,
};
use crate::observation::{Actuation, Drop, DropCounts, Observation, plausible};

/// MAVLink v2 start-of-frame marker.
const MAGIC: u8 = 0xFD;
/// Magic, length, incompat and compat flags, sequence, sysid, compid, 3-byte message id.
const HEADER_LEN: usize = 10;
const CRC_LEN: usize = 2;
const SIGNATURE_LEN: usize = 13;
/// The only incompatibility flag of standard MAVLink 2; its signature is skipped, not checked.
const IFLAG_SIGNED: u8 = 0x01;
/// The longest frame: a signed one with a 255-byte payload.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + 255 + CRC_LEN + SIGNATURE_LEN;
/// Receive buffer size; bytes beyond a pending partial frame are fed through it in chunks.
const RX_BUFFER_LEN: usize = 2048;

/// `mode` of HIL_ACTUATOR_CONTROLS and HEARTBEAT bits.
pub const MODE_SAFETY_ARMED: u8 = 128;
pub const MODE_HIL_ENABLED: u8 = 32;
/// HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP.
pub const FLAG_LOCKSTEP: u64 = 1;

/// Whether `msgid` is in the dialect, so that its CRC_EXTRA is known. `extra_crc` is a cheap
/// match that gives 0 for unknown ids; only ids whose CRC_EXTRA is 0 need the slow look-up.
fn known_message(msgid: u32) -> bool {
    MavMessage::extra_crc(msgid) != 0 || MavMessage::default_message_from_id(msgid).is_some()
}

/// One frame that passed its checksum, borrowed from the receive buffer.
struct Frame<'a> {
    sysid: u8,
    msgid: u32,
    payload: &'a [u8],
}

/// Incremental MAVLink v2 framing over a fixed buffer, with byte accounting.
struct Framer {
    buf: [u8; RX_BUFFER_LEN],
    len: usize,
    /// Bytes ever fed.
    bytes_in: u64,
    /// Bytes of frames that passed their checksum and were handed on.
    frame_bytes: u64,
    /// Frames that passed their checksum and were handed on.
    frames_valid: u64,
    /// Candidate frames refused while framing (Malformed or BadCrc); each costs its magic byte.
    rejected: u64,
    /// Where each valid frame began in the byte stream (tests tell phantoms apart with it).
    #[cfg(test)]
    valid_starts: Vec<u64>,
}

impl Framer {
    fn new() -> Self {
        Self {
            buf: [0; RX_BUFFER_LEN],
            len: 0,
            bytes_in: 0,
            frame_bytes: 0,
            frames_valid: 0,
            rejected: 0,
            #[cfg(test)]
            valid_starts: Vec::new(),
        }
    }

    /// Frames `bytes` after whatever was pending and hands every valid frame to `on_frame`.
    fn feed(
        &mut self,
        mut bytes: &[u8],
        drops: &mut DropCounts,
        mut on_frame: impl FnMut(Frame<'_>, &mut DropCounts),
    ) {
        self.bytes_in += bytes.len() as u64;
        while !bytes.is_empty() {
            // After a scan less than one frame is pending, so there is always room here.
            let n = (RX_BUFFER_LEN - self.len).min(bytes.len());
            self.buf[self.len..self.len + n].copy_from_slice(&bytes[..n]);
            self.len += n;
            bytes = &bytes[n..];
            let used = self.scan(drops, &mut on_frame);
            self.buf.copy_within(used..self.len, 0);
            self.len -= used;
        }
    }

    /// Consumes every complete frame and all garbage in the buffer; returns the bytes consumed.
    fn scan(
        &mut self,
        drops: &mut DropCounts,
        on_frame: &mut impl FnMut(Frame<'_>, &mut DropCounts),
    ) -> usize {
        let mut pos = 0;
        while pos < self.len {
            let Some(skip) = self.buf[pos..self.len].iter().position(|&b| b == MAGIC) else {
                drops.bytes_skipped += (self.len - pos) as u64;
                return self.len;
            };
            drops.bytes_skipped += skip as u64;
            pos += skip;
            let avail = &self.buf[pos..self.len];
            if avail.len() < HEADER_LEN {
                break;
            }
            let payload_len = usize::from(avail[1]);
            let incompat = avail[2];
            let msgid = u32::from_le_bytes([avail[7], avail[8], avail[9], 0]);
            // Without a known message there is no CRC_EXTRA to check the frame with.
            if incompat & !IFLAG_SIGNED != 0 || !known_message(msgid) {
                drops.count(Drop::Malformed);
                self.rejected += 1;
                pos += 1;
                continue;
            }
            let signature = if incompat & IFLAG_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            let frame_len = HEADER_LEN + payload_len + CRC_LEN + signature;
            if avail.len() < frame_len {
                break;
            }
            let crc_at = HEADER_LEN + payload_len;
            let crc = u16::from_le_bytes([avail[crc_at], avail[crc_at + 1]]);
            if crc != mavlink::calculate_crc(&avail[1..crc_at], MavMessage::extra_crc(msgid)) {
                drops.count(Drop::BadCrc);
                self.rejected += 1;
                pos += 1;
                continue;
            }
            self.frames_valid += 1;
            self.frame_bytes += frame_len as u64;
            #[cfg(test)]
            self.valid_starts
                .push(self.bytes_in - self.len as u64 + pos as u64);
            let frame = Frame {
                sysid: avail[5],
                msgid,
                payload: &avail[HEADER_LEN..crc_at],
            };
            on_frame(frame, drops);
            pos += frame_len;
        }
        pos
    }

    /// The end of a datagram: no more bytes will come for the frame pending, if any (a datagram
    /// carries whole frames), so its candidate is refused as Malformed, costing its magic byte
    /// like any refused candidate, and the bytes after that magic are scanned again on their own.
    /// Nothing is left pending, so a cut frame cannot take the next datagram's bytes as its own
    /// tail, nor hold back the frames behind it.
    fn end_datagram(
        &mut self,
        drops: &mut DropCounts,
        mut on_frame: impl FnMut(Frame<'_>, &mut DropCounts),
    ) {
        // A scan leaves only a frame start (a magic) pending; each round refuses one.
        while self.len > 0 {
            drops.count(Drop::Malformed);
            self.rejected += 1;
            self.buf.copy_within(1..self.len, 0);
            self.len -= 1;
            let used = self.scan(drops, &mut on_frame);
            self.buf.copy_within(used..self.len, 0);
            self.len -= used;
        }
    }

    /// Bytes waiting for the rest of their frame.
    #[cfg(test)]
    fn pending(&self) -> usize {
        self.len
    }
}

/// Sequence numbering and serialisation of outgoing frames.
struct Sender {
    sysid: u8,
    compid: u8,
    seq: u8,
}

impl Sender {
    /// Appends one MAVLink v2 frame of `data` to `out`, serialised on the stack.
    fn push<D: MessageData>(&mut self, data: &D, out: &mut Vec<u8>) {
        let header = MavHeader {
            system_id: u32::from(self.sysid),
            component_id: self.compid,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_data(header, data);
        out.extend_from_slice(raw.raw_bytes());
    }
}

/// Which system a receiver listens to and the time stamp it has reached.
struct Peer {
    sysid: Option<u8>,
    last_time: Option<u64>,
    frames_ok: u64,
}

impl Peer {
    fn check_system(&self, sysid: u8) -> Result<(), Drop> {
        match self.sysid {
            Some(peer) if peer != sysid => Err(Drop::OtherSystem),
            _ => Ok(()),
        }
    }

    /// Takes a message at `time_usec` from `sysid`: locks onto that system on its first
    /// accepted message. `strict` refuses a repeated time stamp, otherwise only a backward one.
    fn accept(&mut self, sysid: u8, time_usec: u64, strict: bool) -> Result<(), Drop> {
        if let Some(last) = self.last_time
            && (time_usec < last || (strict && time_usec == last))
        {
            return Err(Drop::StaleTime);
        }
        self.sysid = Some(sysid);
        self.last_time = Some(time_usec);
        self.frames_ok += 1;
        Ok(())
    }
}

fn deser<D: MessageData>(payload: &[u8]) -> Result<D, Drop> {
    D::deser(MavlinkVersion::V2, payload).map_err(|_| Drop::Malformed)
}

/// Settings of the flight-controller end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeConfig {
    /// Our system id (default 1).
    pub sysid: u8,
    /// Our component id (default 1, MAV_COMP_ID_AUTOPILOT1).
    pub compid: u8,
    /// Listen only to this system; `None` locks onto the first system whose state is accepted.
    pub peer_sysid: Option<u8>,
    /// Where local NED (0, 0, 0) is on the globe.
    pub origin: Origin,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            sysid: 1,
            compid: 1,
            peer_sysid: None,
            origin: Origin::default(),
        }
    }
}

/// The flight-controller end of PX4-style HIL: actuators out, vehicle states in.
pub struct MavlinkBridge {
    origin: Origin,
    sender: Sender,
    framer: Framer,
    drops: DropCounts,
    peer: Peer,
}

impl MavlinkBridge {
    /// After the vehicle went silent: its next state may start a new clock (a restarted
    /// simulator counts from 0 again), so the next time stamp is taken whatever it is. The
    /// system id stays locked.
    pub fn restart_clock(&mut self) {
        self.peer.last_time = None;
    }

    pub fn new(cfg: BridgeConfig) -> Self {
        Self {
            origin: cfg.origin,
            sender: Sender {
                sysid: cfg.sysid,
                compid: cfg.compid,
                seq: 0,
            },
            framer: Framer::new(),
            drops: DropCounts::default(),
            peer: Peer {
                sysid: cfg.peer_sysid,
                last_time: None,
                frames_ok: 0,
            },
        }
    }

    /// Appends one HIL_ACTUATOR_CONTROLS frame to `out`: `controls[i] = omega[i] / omega_max` for
    /// rotors 1–4 (clamped to [0, 1], non-finite → 0), the other 12 zero; `mode` 160
    /// (SAFETY_ARMED | HIL_ENABLED) when armed, else 32 with every control 0; `flags` LOCKSTEP
    /// when lockstep; `time_usec` that of `a`.
    pub fn encode_actuation(&mut self, a: &Actuation, out: &mut Vec<u8>) {
        let mut controls = [0.0f32; 16];
        if a.armed {
            for (c, omega) in controls.iter_mut().zip(a.omega) {
                let u = omega / a.omega_max;
                *c = if u.is_finite() {
                    u.clamp(0.0, 1.0) as f32
                } else {
                    0.0
                };
            }
        }
        let mode = if a.armed {
            MODE_SAFETY_ARMED | MODE_HIL_ENABLED
        } else {
            MODE_HIL_ENABLED
        };
        let msg = HIL_ACTUATOR_CONTROLS_DATA {
            time_usec: a.time_usec,
            flags: HilActuatorControlsFlags::from_bits_retain(if a.lockstep {
                FLAG_LOCKSTEP
            } else {
                0
            }),
            controls,
            mode: MavModeFlag::from_bits_retain(mode),
        };
        self.sender.push(&msg, out);
    }

    /// Appends one HEARTBEAT to `out`: a generic-autopilot quadrotor in HIL, base mode
    /// HIL_ENABLED plus SAFETY_ARMED when armed, status ACTIVE when armed else STANDBY.
    pub fn encode_heartbeat(&mut self, armed: bool, out: &mut Vec<u8>) {
        let mut base_mode = MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED;
        if armed {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let msg = HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
            base_mode,
            system_status: if armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        };
        self.sender.push(&msg, out);
    }

    /// Parses every complete frame in `bytes` (a datagram or the next chunk of a stream) and
    /// calls `on_state` for each accepted HIL_STATE_QUATERNION or ODOMETRY (LOCAL_NED pose,
    /// BODY_FRD twist) of the peer. Everything else is counted in [`MavlinkBridge::drops`]:
    /// garbage bytes (skipped), bad headers and unknown ids (Malformed), bad checksums, other
    /// systems, unused messages, implausible states (BadValue) and non-advancing time stamps.
    /// The first system whose state is accepted becomes the peer, unless one was configured.
    pub fn feed(&mut self, bytes: &[u8], on_state: &mut dyn FnMut(Observation)) {
        let Self {
            origin,
            framer,
            drops,
            peer,
            ..
        } = self;
        framer.feed(bytes, drops, |frame, drops| {
            match Self::observe(origin, peer, &frame) {
                Ok(obs) => on_state(obs),
                Err(why) => drops.count(why),
            }
        });
    }

    /// Ends a datagram fed with [`MavlinkBridge::feed`]: a frame it left incomplete is dropped
    /// (Malformed) instead of waiting for the next datagram, and any frame found behind that
    /// frame's start goes to `on_state` as in `feed`. Call it after every datagram of a datagram
    /// link (UDP); a byte stream (serial) has no such boundary.
    pub fn end_datagram(&mut self, on_state: &mut dyn FnMut(Observation)) {
        let Self {
            origin,
            framer,
            drops,
            peer,
            ..
        } = self;
        framer.end_datagram(drops, |frame, drops| {
            match Self::observe(origin, peer, &frame) {
                Ok(obs) => on_state(obs),
                Err(why) => drops.count(why),
            }
        });
    }

    fn observe(origin: &Origin, peer: &mut Peer, frame: &Frame<'_>) -> Result<Observation, Drop> {
        peer.check_system(frame.sysid)?;
        let (time_usec, ned) = match frame.msgid {
            HIL_STATE_QUATERNION_DATA::ID => {
                let m: HIL_STATE_QUATERNION_DATA = deser(frame.payload)?;
                (m.time_usec, from_hil_state(origin, &m)?)
            }
            ODOMETRY_DATA::ID => {
                let m: ODOMETRY_DATA = deser(frame.payload)?;
                if m.frame_id != MavFrame::MAV_FRAME_LOCAL_NED
                    || m.child_frame_id != MavFrame::MAV_FRAME_BODY_FRD
                {
                    return Err(Drop::Unused);
                }
                (m.time_usec, from_odometry(&m)?)
            }
            _ => return Err(Drop::Unused),
        };
        let state = model_from_ned(&ned);
        if !plausible(&state) {
            return Err(Drop::BadValue);
        }
        peer.accept(frame.sysid, time_usec, true)?;
        Ok(Observation { time_usec, state })
    }

    /// Every drop so far, by reason.
    pub fn drops(&self) -> &DropCounts {
        &self.drops
    }

    /// States accepted and handed to `on_state` so far.
    pub fn frames_ok(&self) -> u64 {
        self.peer.frames_ok
    }

    /// The system listened to: configured, or locked onto at its first accepted state.
    pub fn peer_sysid(&self) -> Option<u8> {
        self.peer.sysid
    }
}

fn quat(q: [f32; 4]) -> [f64; 4] {
    q.map(f64::from)
}

fn from_hil_state(origin: &Origin, m: &HIL_STATE_QUATERNION_DATA) -> Result<NedState, Drop> {
    let q = quat(m.attitude_quaternion);
    let (roll, pitch, yaw) = euler_from_quat(q).ok_or(Drop::BadValue)?;
    let (n, e, d) = origin.to_local(m.lat, m.lon, m.alt);
    Ok(NedState {
        pos_ned: [n, e, d],
        vel_ned: [m.vx, m.vy, m.vz].map(|v| f64::from(v) * 0.01),
        roll,
        pitch,
        yaw,
        body_rates: [m.rollspeed, m.pitchspeed, m.yawspeed].map(f64::from),
    })
}

fn from_odometry(m: &ODOMETRY_DATA) -> Result<NedState, Drop> {
    let q = quat(m.q);
    let (roll, pitch, yaw) = euler_from_quat(q).ok_or(Drop::BadValue)?;
    let v_frd = [m.vx, m.vy, m.vz].map(f64::from);
    Ok(NedState {
        pos_ned: [m.x, m.y, m.z].map(f64::from),
        vel_ned: rotate_frd_to_ned(q, v_frd).ok_or(Drop::BadValue)?,
        roll,
        pitch,
        yaw,
        body_rates: [m.rollspeed, m.pitchspeed, m.yawspeed].map(f64::from),
    })
}

/// Settings of the simulator end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleConfig {
    /// Our system id (default 2).
    pub sysid: u8,
    /// Our component id (default 200, where PX4's simulators send HIL from).
    pub compid: u8,
    /// Where local NED (0, 0, 0) is on the globe.
    pub origin: Origin,
    /// Send ODOMETRY (LOCAL_NED / BODY_FRD) instead of HIL_STATE_QUATERNION.
    pub odometry: bool,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self {
            sysid: 2,
            compid: 200,
            origin: Origin::default(),
            odometry: false,
        }
    }
}

/// One HIL_ACTUATOR_CONTROLS as received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorFrame {
    pub time_usec: u64,
    /// Normalised outputs; rotors 1–4 are `controls[0..4]` in [0, 1].
    pub controls: [f32; 16],
    /// MAV_MODE_FLAG bits.
    pub mode: u8,
    /// HIL_ACTUATOR_CONTROLS_FLAGS bits.
    pub flags: u64,
}

impl ActuatorFrame {
    /// Whether the flight controller has armed the motors (SAFETY_ARMED).
    pub fn armed(&self) -> bool {
        self.mode & MODE_SAFETY_ARMED != 0
    }

    /// Whether the flight controller runs in lockstep with the simulator.
    pub fn lockstep(&self) -> bool {
        self.flags & FLAG_LOCKSTEP != 0
    }

    /// Rotor speeds of rotors 1–4: `controls[0..4] · omega_max`, clamped to [0, omega_max],
    /// non-finite → 0.
    pub fn omega(&self, omega_max: f64) -> [f64; 4] {
        [0, 1, 2, 3].map(|i| {
            let w = f64::from(self.controls[i]) * omega_max;
            if w.is_finite() {
                w.clamp(0.0, omega_max.max(0.0))
            } else {
                0.0
            }
        })
    }
}

/// The simulator end of PX4-style HIL: vehicle states out, actuators in.
pub struct MavlinkVehicle {
    origin: Origin,
    odometry: bool,
    sender: Sender,
    framer: Framer,
    drops: DropCounts,
    peer: Peer,
    /// The simulator's own time (µs), once told: a command answering a later time is not for
    /// this session of it.
    now_usec: Option<u64>,
}

impl MavlinkVehicle {
    pub fn new(cfg: VehicleConfig) -> Self {
        Self {
            origin: cfg.origin,
            odometry: cfg.odometry,
            sender: Sender {
                sysid: cfg.sysid,
                compid: cfg.compid,
                seq: 0,
            },
            framer: Framer::new(),
            drops: DropCounts::default(),
            peer: Peer {
                sysid: None,
                last_time: None,
                frames_ok: 0,
            },
            now_usec: None,
        }
    }

    /// The simulator's time now (µs): from here on, a command answering a later time is
    /// dropped as [`Drop::FutureTime`] rather than taken as the newest (after which every command
    /// answering the simulator's real, earlier time would look stale).
    pub fn set_clock(&mut self, now_usec: u64) {
        self.now_usec = Some(now_usec);
    }

    /// Appends one HIL_STATE_QUATERNION (or ODOMETRY) frame of the model state `state` (z up)
    /// at `time_usec` to `out`. Values beyond the wire's range saturate.
    pub fn encode_state(&mut self, time_usec: u64, state: &[f64; 12], out: &mut Vec<u8>) {
        let ned = ned_from_model(state);
        let q = quat_from_euler(ned.roll, ned.pitch, ned.yaw).map(|c| c as f32);
        let [p, q_rate, r] = ned.body_rates.map(|w| w as f32);
        if self.odometry {
            // Rotate with the quaternion as sent, so the receiver's inverse is exact.
            let v_frd = rotate_ned_to_frd(quat(q), ned.vel_ned).unwrap_or([f64::NAN; 3]);
            let mut pose_covariance = [0.0f32; 21];
            let mut velocity_covariance = [0.0f32; 21];
            // NaN first element: covariance unknown.
            pose_covariance[0] = f32::NAN;
            velocity_covariance[0] = f32::NAN;
            let msg = ODOMETRY_DATA {
                time_usec,
                x: ned.pos_ned[0] as f32,
                y: ned.pos_ned[1] as f32,
                z: ned.pos_ned[2] as f32,
                q,
                vx: v_frd[0] as f32,
                vy: v_frd[1] as f32,
                vz: v_frd[2] as f32,
                rollspeed: p,
                pitchspeed: q_rate,
                yawspeed: r,
                pose_covariance,
                velocity_covariance,
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                reset_counter: 0,
                estimator_type: Default::default(),
                quality: 100,
            };
            self.sender.push(&msg, out);
        } else {
            let [n, e, d] = ned.pos_ned;
            let (lat, lon, alt) = self.origin.to_geodetic(n, e, d);
            // `as` saturates (and maps NaN to 0), which is what the i16/u16 fields need.
            let [vx, vy, vz] = ned.vel_ned.map(|v| (v * 100.0).round() as i16);
            let speed = (ned.vel_ned.iter().map(|v| v * v).sum::<f64>().sqrt() * 100.0) as u16;
            let msg = HIL_STATE_QUATERNION_DATA {
                time_usec,
                attitude_quaternion: q,
                rollspeed: p,
                pitchspeed: q_rate,
                yawspeed: r,
                lat,
                lon,
                alt,
                vx,
                vy,
                vz,
                ind_airspeed: speed,
                true_airspeed: speed,
                xacc: 0,
                yacc: 0,
                zacc: 0,
            };
            self.sender.push(&msg, out);
        }
    }

    /// Parses every complete frame in `bytes` and calls `on_actuators` for each accepted
    /// HIL_ACTUATOR_CONTROLS, locking onto the first system sending them. Counts drops like
    /// [`MavlinkBridge::feed`]; non-finite controls are BadValue. A repeated time stamp is
    /// StaleTime only in lockstep (one command per state); free-running controllers may send
    /// several commands for one state, so there only a backward time stamp is stale.
    pub fn feed(&mut self, bytes: &[u8], on_actuators: &mut dyn FnMut(ActuatorFrame)) {
        let Self {
            framer,
            drops,
            peer,
            now_usec,
            ..
        } = self;
        let now = *now_usec;
        framer.feed(bytes, drops, |frame, drops| {
            match Self::actuators(peer, now, &frame) {
                Ok(a) => on_actuators(a),
                Err(why) => drops.count(why),
            }
        });
    }

    fn actuators(
        peer: &mut Peer,
        now_usec: Option<u64>,
        frame: &Frame<'_>,
    ) -> Result<ActuatorFrame, Drop> {
        peer.check_system(frame.sysid)?;
        if frame.msgid != HIL_ACTUATOR_CONTROLS_DATA::ID {
            return Err(Drop::Unused);
        }
        let m: HIL_ACTUATOR_CONTROLS_DATA = deser(frame.payload)?;
        if !m.controls.iter().all(|c| c.is_finite()) {
            return Err(Drop::BadValue);
        }
        let a = ActuatorFrame {
            time_usec: m.time_usec,
            controls: m.controls,
            mode: m.mode.bits(),
            flags: m.flags.bits(),
        };
        peer.check_system(frame.sysid)?;
        if now_usec.is_some_and(|now| a.time_usec > now) {
            return Err(Drop::FutureTime);
        }
        peer.accept(frame.sysid, a.time_usec, a.lockstep())?;
        Ok(a)
    }

    /// Every drop so far, by reason.
    pub fn drops(&self) -> &DropCounts {
        &self.drops
    }

    /// Actuator frames accepted and handed to `on_actuators` so far.
    pub fn frames_ok(&self) -> u64 {
        self.peer.frames_ok
    }

    /// The flight controller's system id, once its first command was accepted.
    pub fn peer_sysid(&self) -> Option<u8> {
        self.peer.sysid
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config as ProptestConfig, TestCaseError, TestRunner};
    use std::f64::consts::PI;

    const OMEGA_MAX: f64 = 300.829_112_589_772_14;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    fn sample_state(k: f64) -> [f64; 12] {
        [
            1.0 + k,
            -2.0 * k,
            3.0 + 0.5 * k,
            0.4,
            -0.3 * k,
            1.2,
            0.1 * k,
            -0.2,
            0.3 + 0.01 * k,
            0.5,
            -0.25,
            0.125 * k,
        ]
    }

    fn states_frames(vehicle: &mut MavlinkVehicle, states: &[(u64, [f64; 12])]) -> Vec<u8> {
        let mut out = Vec::new();
        for (t, s) in states {
            vehicle.encode_state(*t, s, &mut out);
        }
        out
    }

    fn observe(bridge: &mut MavlinkBridge, bytes: &[u8]) -> Vec<Observation> {
        let mut got = Vec::new();
        bridge.feed(bytes, &mut |o| got.push(o));
        got
    }

    fn actuate(vehicle: &mut MavlinkVehicle, bytes: &[u8]) -> Vec<ActuatorFrame> {
        let mut got = Vec::new();
        vehicle.feed(bytes, &mut |a| got.push(a));
        got
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(2.0 * PI);
        d.min(2.0 * PI - d)
    }

    /// The largest error per quantity: position, velocity, attitude, rates.
    fn errors(sent: &[f64; 12], got: &[f64; 12]) -> [f64; 4] {
        let max = |r: std::ops::Range<usize>, f: &dyn Fn(f64, f64) -> f64| {
            r.map(|i| f(sent[i], got[i])).fold(0.0, f64::max)
        };
        let abs = |a: f64, b: f64| (a - b).abs();
        [
            max(0..3, &abs),
            max(3..6, &abs),
            max(6..9, &angle_diff),
            max(9..12, &abs),
        ]
    }

    fn armed(omega: [f64; 4], time_usec: u64) -> Actuation {
        Actuation {
            time_usec,
            omega,
            omega_max: OMEGA_MAX,
            armed: true,
            lockstep: true,
        }
    }

    fn state_strategy(pos: f64, vel: f64) -> impl Strategy<Value = [f64; 12]> {
        (
            proptest::array::uniform3(-pos..pos),
            proptest::array::uniform3(-vel..vel),
            (-3.1f64..3.1, -1.2f64..1.2, -3.1f64..3.1),
            proptest::array::uniform3(-8f64..8.0),
        )
            .prop_map(|(p, v, (phi, theta, psi), w)| {
                let mut s = [0.0; 12];
                s[0..3].copy_from_slice(&p);
                s[3..6].copy_from_slice(&v);
                s[6..9].copy_from_slice(&[phi, theta, psi]);
                s[9..12].copy_from_slice(&w);
                s
            })
    }

    proptest! {
        #[test]
        fn a_state_comes_back_through_hil_state_quaternion_within_the_wire_quantization(
            s in state_strategy(1000.0, 50.0)
        ) {
            let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
            let mut bridge = MavlinkBridge::new(BridgeConfig::default());
            let got = observe(&mut bridge, &states_frames(&mut vehicle, &[(7, s)]));
            prop_assert_eq!(got.len(), 1);
            prop_assert_eq!(got[0].time_usec, 7);
            let [p, v, a, w] = errors(&s, &got[0].state);
            prop_assert!(p <= 0.012, "position off by {p}");
            prop_assert!(v <= 0.01, "velocity off by {v}");
            prop_assert!(a <= 1e-6, "attitude off by {a}");
            prop_assert!(w <= 1e-6, "rates off by {w}");
        }

        #[test]
        fn a_state_comes_back_through_odometry_within_f32_precision(
            s in state_strategy(50.0, 10.0)
        ) {
            let cfg = VehicleConfig { odometry: true, ..VehicleConfig::default() };
            let mut vehicle = MavlinkVehicle::new(cfg);
            let mut bridge = MavlinkBridge::new(BridgeConfig::default());
            let got = observe(&mut bridge, &states_frames(&mut vehicle, &[(7, s)]));
            prop_assert_eq!(got.len(), 1);
            let [p, v, a, w] = errors(&s, &got[0].state);
            prop_assert!(p <= 1e-5, "position off by {p}");
            prop_assert!(v <= 1e-5, "velocity off by {v}");
            prop_assert!(a <= 1e-6, "attitude off by {a}");
            prop_assert!(w <= 1e-6, "rates off by {w}");
        }

        #[test]
        fn rotor_speeds_come_back_through_hil_actuator_controls(
            omega in proptest::array::uniform4(0.0..OMEGA_MAX), t in any::<u64>()
        ) {
            let mut bridge = MavlinkBridge::new(BridgeConfig::default());
            let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
            let mut out = Vec::new();
            bridge.encode_actuation(&armed(omega, t), &mut out);
            let got = actuate(&mut vehicle, &out);
            prop_assert_eq!(got.len(), 1);
            prop_assert_eq!(got[0].time_usec, t);
            for (w, back) in omega.iter().zip(got[0].omega(OMEGA_MAX)) {
                prop_assert!((w - back).abs() <= OMEGA_MAX * 1e-7);
            }
        }
    }

    #[test]
    fn controls_are_omega_over_omega_max_with_armed_lockstep_mode_and_flags() {
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut out = Vec::new();
        let omega = [0.5, 0.25, 0.75, 1.0].map(|u| u * OMEGA_MAX);
        bridge.encode_actuation(&armed(omega, 5), &mut out);
        let a = actuate(&mut vehicle, &out)[0];
        assert_eq!(&a.controls[..4], &[0.5, 0.25, 0.75, 1.0]);
        assert!(a.controls[4..].iter().all(|&c| c == 0.0));
        assert_eq!((a.mode, a.flags, a.time_usec), (160, 1, 5));
        assert!(a.armed() && a.lockstep());
    }

    #[test]
    fn disarmed_controls_are_all_zero_with_mode_hil_only() {
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut out = Vec::new();
        let a = Actuation {
            armed: false,
            lockstep: false,
            ..armed([OMEGA_MAX; 4], 9)
        };
        bridge.encode_actuation(&a, &mut out);
        let got = actuate(&mut vehicle, &out)[0];
        assert_eq!(got.controls, [0.0; 16]);
        assert_eq!((got.mode, got.flags), (32, 0));
        assert!(!got.armed() && !got.lockstep());
        assert_eq!(got.omega(OMEGA_MAX), [0.0; 4]);
    }

    #[test]
    fn omega_clamps_to_the_rotor_range_and_zeroes_non_finite_controls() {
        let mut controls = [0.0f32; 16];
        controls[..4].copy_from_slice(&[-0.5, 1.5, f32::NAN, f32::INFINITY]);
        let a = ActuatorFrame {
            time_usec: 0,
            controls,
            mode: 160,
            flags: 1,
        };
        assert_eq!(a.omega(OMEGA_MAX), [0.0, OMEGA_MAX, 0.0, 0.0]);
    }

    #[test]
    fn out_of_range_rotor_speeds_are_clamped_into_the_controls() {
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut out = Vec::new();
        let a = Actuation {
            omega_max: 0.0,
            ..armed([1.0; 4], 1)
        };
        bridge.encode_actuation(&a, &mut out);
        bridge.encode_actuation(&armed([-1.0, 2.0 * OMEGA_MAX, f64::NAN, 1.0], 2), &mut out);
        let got = actuate(&mut vehicle, &out);
        assert_eq!(&got[0].controls[..4], &[0.0; 4]);
        assert_eq!(
            &got[1].controls[..4],
            &[0.0, 1.0, 0.0, (1.0 / OMEGA_MAX) as f32]
        );
    }

    #[test]
    fn actuator_controls_and_heartbeat_are_byte_identical_to_pymavlinks() {
        // Packed by pymavlink 2.4.50 (MAVLINK20=1, common) from sysid 1, compid 1, seq 0.
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let mut out = Vec::new();
        let omega = [0.5, 0.25, 0.75, 1.0].map(|u| u * OMEGA_MAX);
        bridge.encode_actuation(&armed(omega, 123_456), &mut out);
        assert_eq!(
            out,
            hex(
                "fd5100000001015d000040e201000000000001000000000000000000003f0000803e0000403f0000\
                803f0000000000000000000000000000000000000000000000000000000000000000000000000000\
                00000000000000000000a0ad43"
            )
        );
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        out.clear();
        bridge.encode_heartbeat(true, &mut out);
        assert_eq!(out, hex("fd090000000101000000000000000200a00403bb68"));
    }

    #[test]
    fn states_packed_by_pymavlink_decode_to_the_model_frame() {
        // pymavlink 2.4.50, sysid 2, compid 200: HIL_STATE_QUATERNION at 1 s (yaw 45°, rates
        // 0.1/−0.2/0.3, +100/−50 1e-7° and +1500 mm from the default origin, v = 123/−45/−67
        // cm/s; its payload is truncated of trailing zeros) and ODOMETRY at 2 s (identity
        // attitude, x/y/z 1.5/−2.5/−3, v 0.5/0.25/−0.125 FRD, rates 0.01/0.02/0.03).
        let bytes = hex(
            "fd3900000002c873000040420f00000000005e836c3f000000000000000014efc33ecdcccc3dcdcc\
            4cbe9a99993eb052401c12f417051c7807007b00d3ffbdff8f008fee63fde900000002c84b010080\
            841e00000000000000c03f000020c0000040c00000803f0000000000000000000000000000003f00\
            00803e000000be0ad7233c0ad7a33c8fc2f53c0000c07f0000000000000000000000000000000000\
            00000000000000000000000000000000000000000000000000000000000000000000000000000000\
            00000000000000000000000000000000000000000000000000c07f00000000000000000000000000\
            00000000000000000000000000000000000000000000000000000000000000000000000000000000\
            000000000000000000000000000000000000000000000000000000010c000064d585",
        );
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let got = observe(&mut bridge, &bytes);
        assert_eq!(*bridge.drops(), DropCounts::default());
        assert_eq!(got.len(), 2, "{:?}", bridge.drops());
        let (h, o) = (got[0], got[1]);
        assert_eq!((h.time_usec, o.time_usec), (1_000_000, 2_000_000));
        let q = Origin::default().quantization();
        let expect_h = [
            100.0 * q[0],
            50.0 * q[1],
            1.5,
            1.23,
            0.45,
            0.67,
            0.0,
            0.0,
            -PI / 4.0,
            0.1,
            0.2,
            -0.3,
        ];
        for (i, (a, b)) in h.state.iter().zip(expect_h).enumerate() {
            assert!(
                (a - b).abs() < 1e-6,
                "HIL_STATE_QUATERNION [{i}] {a} vs {b}"
            );
        }
        let expect_o = [
            1.5, 2.5, 3.0, 0.5, -0.25, 0.125, 0.0, 0.0, 0.0, 0.01, -0.02, -0.03,
        ];
        for (i, (a, b)) in o.state.iter().zip(expect_o).enumerate() {
            assert!((a - b).abs() < 1e-6, "ODOMETRY [{i}] {a} vs {b}");
        }
    }

    #[test]
    fn the_bridge_locks_onto_the_first_system_and_counts_the_others() {
        let mut two = MavlinkVehicle::new(VehicleConfig::default());
        let mut three = MavlinkVehicle::new(VehicleConfig {
            sysid: 3,
            ..VehicleConfig::default()
        });
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        assert_eq!(bridge.peer_sysid(), None);
        let mut bytes = states_frames(&mut two, &[(1, sample_state(0.0))]);
        bytes.extend(states_frames(&mut three, &[(2, sample_state(1.0))]));
        bytes.extend(states_frames(&mut two, &[(3, sample_state(2.0))]));
        let got = observe(&mut bridge, &bytes);
        assert_eq!(got.iter().map(|o| o.time_usec).collect::<Vec<_>>(), [1, 3]);
        assert_eq!(bridge.peer_sysid(), Some(2));
        assert_eq!(bridge.drops().other_system, 1);
        assert_eq!(bridge.frames_ok(), 2);
    }

    #[test]
    fn a_configured_peer_is_the_only_one_listened_to() {
        let mut two = MavlinkVehicle::new(VehicleConfig::default());
        let mut bridge = MavlinkBridge::new(BridgeConfig {
            peer_sysid: Some(3),
            ..BridgeConfig::default()
        });
        let got = observe(
            &mut bridge,
            &states_frames(&mut two, &[(1, sample_state(0.0))]),
        );
        assert!(got.is_empty());
        assert_eq!(bridge.drops().other_system, 1);
        assert_eq!(bridge.peer_sysid(), Some(3));
    }

    #[test]
    fn the_vehicle_locks_onto_the_first_flight_controller() {
        let mut one = MavlinkBridge::new(BridgeConfig::default());
        let mut seven = MavlinkBridge::new(BridgeConfig {
            sysid: 7,
            ..BridgeConfig::default()
        });
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut out = Vec::new();
        seven.encode_heartbeat(false, &mut out);
        one.encode_actuation(&armed([1.0; 4], 1), &mut out);
        seven.encode_actuation(&armed([1.0; 4], 2), &mut out);
        one.encode_heartbeat(true, &mut out);
        one.encode_actuation(&armed([1.0; 4], 3), &mut out);
        let got = actuate(&mut vehicle, &out);
        assert_eq!(got.iter().map(|a| a.time_usec).collect::<Vec<_>>(), [1, 3]);
        assert_eq!(vehicle.peer_sysid(), Some(1));
        let d = vehicle.drops();
        assert_eq!((d.unused, d.other_system, d.total()), (2, 1, 3));
    }

    #[test]
    fn a_heartbeat_and_actuator_controls_are_unused_by_the_bridge() {
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let mut other = MavlinkBridge::new(BridgeConfig {
            sysid: 2,
            ..BridgeConfig::default()
        });
        let mut out = Vec::new();
        other.encode_heartbeat(true, &mut out);
        other.encode_actuation(&armed([1.0; 4], 1), &mut out);
        assert!(observe(&mut bridge, &out).is_empty());
        assert_eq!(bridge.drops().unused, 2);
        assert_eq!(bridge.peer_sysid(), None);
    }

    #[test]
    fn a_flipped_payload_byte_is_a_bad_crc_and_the_next_frame_still_decodes() {
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut bytes = states_frames(&mut vehicle, &[(1, sample_state(0.0))]);
        let first_len = bytes.len();
        bytes[HEADER_LEN + 3] ^= 0x40;
        bytes.extend(states_frames(&mut vehicle, &[(2, sample_state(1.0))]));
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let got = observe(&mut bridge, &bytes);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].time_usec, 2);
        let d = bridge.drops();
        assert_eq!(d.bad_crc, 1);
        // Only the bad frame's magic was a candidate; the rest of it was skipped.
        assert_eq!(d.bytes_skipped, first_len as u64 - 1);
    }

    #[test]
    fn a_frame_cut_by_the_end_of_a_datagram_does_not_swallow_the_next_datagram() {
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut cut = states_frames(&mut vehicle, &[(1, sample_state(0.0))]);
        // A length byte with a bit set: the frame claims more than any one state frame holds.
        cut[1] |= 0x80;
        let next = states_frames(&mut vehicle, &[(2, sample_state(1.0))]);
        // Fed as a stream, the claim waits for bytes and holds the next frame back.
        let mut stream = MavlinkBridge::new(BridgeConfig::default());
        assert!(observe(&mut stream, &cut).is_empty());
        assert!(observe(&mut stream, &next).is_empty());
        // Ended as a datagram, the cut frame is dropped at once and the next one decodes.
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        assert!(observe(&mut bridge, &cut).is_empty());
        bridge.end_datagram(&mut |_| panic!("a state from a cut frame"));
        assert_eq!(bridge.drops().malformed, 1);
        assert_eq!(bridge.drops().bytes_skipped, cut.len() as u64 - 1);
        assert_eq!(observe(&mut bridge, &next).len(), 1);
        // A frame found behind the refused start is still handed on.
        let mut behind = vec![MAGIC, 200, 0, 0, 0, 2, 200, 115, 0, 0];
        behind.extend(states_frames(&mut vehicle, &[(3, sample_state(2.0))]));
        assert!(observe(&mut bridge, &behind).is_empty());
        let mut got = Vec::new();
        bridge.end_datagram(&mut |o| got.push(o.time_usec));
        assert_eq!(got, [3]);
        assert_eq!(bridge.drops().malformed, 2);
    }

    #[test]
    fn a_stream_split_at_every_byte_boundary_decodes_the_same() {
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut odometry = MavlinkVehicle::new(VehicleConfig {
            odometry: true,
            ..VehicleConfig::default()
        });
        let mut fc = MavlinkBridge::new(BridgeConfig::default());
        let mut bytes = b"\x00junk".to_vec();
        bytes.extend(states_frames(&mut vehicle, &[(1, sample_state(0.0))]));
        fc.encode_heartbeat(true, &mut bytes);
        bytes.extend(states_frames(&mut odometry, &[(2, sample_state(1.0))]));
        bytes.extend(states_frames(&mut vehicle, &[(3, sample_state(2.0))]));
        let mut whole = MavlinkBridge::new(BridgeConfig::default());
        let expect = observe(&mut whole, &bytes);
        assert_eq!(expect.len(), 3);
        for k in 0..=bytes.len() {
            let mut bridge = MavlinkBridge::new(BridgeConfig::default());
            let mut got = observe(&mut bridge, &bytes[..k]);
            got.extend(observe(&mut bridge, &bytes[k..]));
            assert_eq!(got, expect, "split at {k}");
            assert_eq!(bridge.drops(), whole.drops(), "split at {k}");
        }
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let got: Vec<_> = bytes
            .chunks(1)
            .flat_map(|b| observe(&mut bridge, b))
            .collect();
        assert_eq!(got, expect);
        assert_eq!(bridge.drops(), whole.drops());
    }

    #[test]
    fn garbage_between_frames_is_skipped_and_counted() {
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut bytes = b"hello".to_vec();
        bytes.extend(states_frames(&mut vehicle, &[(1, sample_state(0.0))]));
        bytes.extend([0x00, 0x13, 0x37]);
        bytes.extend(states_frames(&mut vehicle, &[(2, sample_state(1.0))]));
        bytes.extend([0xFE, 0x01]);
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        assert_eq!(observe(&mut bridge, &bytes).len(), 2);
        assert_eq!(bridge.drops().bytes_skipped, 10);
        assert_eq!(bridge.drops().total(), 0);
    }

    #[test]
    fn a_false_magic_costs_one_byte_and_does_not_hide_the_frame_behind_it() {
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        // A fake header claiming a 255-byte HEARTBEAT, then a real state inside its span.
        let mut bytes = vec![0xFD, 0xFF, 0x00, 0x00, 0x00, 0x02, 0x01, 0x00, 0x00, 0x00];
        bytes.extend(states_frames(&mut vehicle, &[(1, sample_state(0.0))]));
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        // The state alone cannot complete the fake frame: it waits for more bytes.
        assert!(observe(&mut bridge, &bytes).is_empty());
        let got = observe(&mut bridge, &[0u8; MAX_FRAME_LEN]);
        assert_eq!(got.len(), 1);
        let d = bridge.drops();
        assert_eq!(d.bad_crc, 1);
        assert_eq!(d.bytes_skipped, 9 + MAX_FRAME_LEN as u64);
        assert_eq!(bridge.framer.pending(), 0);
    }

    #[test]
    fn bad_headers_and_unknown_messages_are_malformed() {
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        // Unsupported incompat flag 0x80, then an unknown message id 0xFFFFFF.
        let bytes = [
            0xFD, 0x00, 0x80, 0, 0, 2, 1, 0, 0, 0, 0xAA, 0xBB, //
            0xFD, 0x00, 0x00, 0, 0, 2, 1, 0xFF, 0xFF, 0xFF, 0xAA, 0xBB,
        ];
        assert!(observe(&mut bridge, &bytes).is_empty());
        assert_eq!(bridge.drops().malformed, 2);
        assert_eq!(bridge.drops().bytes_skipped, 22);
    }

    #[test]
    fn odometry_in_other_frames_is_unused_and_invalid_enums_are_malformed() {
        let mut sender = Sender {
            sysid: 2,
            compid: 200,
            seq: 0,
        };
        let mut out = Vec::new();
        let odometry = |frame_id| ODOMETRY_DATA {
            time_usec: 1,
            q: [1.0, 0.0, 0.0, 0.0],
            frame_id,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..ODOMETRY_DATA::default()
        };
        sender.push(&odometry(MavFrame::MAV_FRAME_BODY_FRD), &mut out);
        let mut bad_enum = MAVLinkV2MessageRaw::new();
        let header = MavHeader {
            system_id: 2,
            component_id: 200,
            sequence: 1,
        };
        bad_enum.serialize_message_data(header, &odometry(MavFrame::MAV_FRAME_LOCAL_NED));
        // Rewrite frame_id to 250 (no such MAV_FRAME) and fix the checksum.
        let mut frame = bad_enum.raw_bytes().to_vec();
        let len = usize::from(frame[1]);
        frame[HEADER_LEN + 228] = 250;
        let crc = mavlink::calculate_crc(&frame[1..HEADER_LEN + len], ODOMETRY_DATA::EXTRA_CRC);
        frame[HEADER_LEN + len..][..2].copy_from_slice(&crc.to_le_bytes());
        out.extend(frame);
        sender.push(&odometry(MavFrame::MAV_FRAME_LOCAL_NED), &mut out);
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        assert_eq!(observe(&mut bridge, &out).len(), 1);
        let d = bridge.drops();
        assert_eq!((d.unused, d.malformed, d.total()), (1, 1, 2));
    }

    #[test]
    fn non_advancing_time_is_stale() {
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let s = sample_state(0.0);
        let bytes = states_frames(&mut vehicle, &[(10, s), (10, s), (9, s), (11, s)]);
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        let got = observe(&mut bridge, &bytes);
        assert_eq!(
            got.iter().map(|o| o.time_usec).collect::<Vec<_>>(),
            [10, 11]
        );
        assert_eq!(bridge.drops().stale_time, 2);
    }

    #[test]
    fn a_repeated_command_is_stale_only_in_lockstep() {
        let mut fc = MavlinkBridge::new(BridgeConfig::default());
        let mut out = Vec::new();
        let free = Actuation {
            lockstep: false,
            ..armed([1.0; 4], 5)
        };
        for a in [
            armed([1.0; 4], 5),
            armed([1.0; 4], 5),
            free,
            armed([1.0; 4], 4),
        ] {
            fc.encode_actuation(&a, &mut out);
        }
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        assert_eq!(actuate(&mut vehicle, &out).len(), 2);
        assert_eq!(vehicle.drops().stale_time, 2);
    }

    #[test]
    fn implausible_or_non_finite_states_are_bad_values() {
        let mut hil = MavlinkVehicle::new(VehicleConfig::default());
        let mut odo = MavlinkVehicle::new(VehicleConfig {
            odometry: true,
            ..VehicleConfig::default()
        });
        let mut far = sample_state(0.0);
        far[0] = 2e4;
        let mut nan_angle = sample_state(0.0);
        nan_angle[7] = f64::NAN;
        let mut nan_rate = sample_state(0.0);
        nan_rate[10] = f64::NAN;
        let mut bytes = states_frames(&mut hil, &[(1, nan_angle), (2, nan_rate)]);
        bytes.extend(states_frames(&mut odo, &[(3, far), (4, nan_angle)]));
        // A zero quaternion from a hand-made frame.
        Sender {
            sysid: 2,
            compid: 200,
            seq: 9,
        }
        .push(&HIL_STATE_QUATERNION_DATA::default(), &mut bytes);
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        assert!(observe(&mut bridge, &bytes).is_empty());
        assert_eq!(bridge.drops().bad_value, 5);
        assert_eq!(bridge.peer_sysid(), None);
    }

    #[test]
    fn non_finite_controls_are_bad_values() {
        let mut out = Vec::new();
        let mut controls = [0.0f32; 16];
        controls[9] = f32::NAN;
        Sender {
            sysid: 1,
            compid: 1,
            seq: 0,
        }
        .push(
            &HIL_ACTUATOR_CONTROLS_DATA {
                controls,
                ..HIL_ACTUATOR_CONTROLS_DATA::default()
            },
            &mut out,
        );
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        assert!(actuate(&mut vehicle, &out).is_empty());
        assert_eq!(vehicle.drops().bad_value, 1);
    }

    #[test]
    fn a_large_chunk_of_garbage_passes_through_the_bounded_buffer() {
        let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
        let mut bytes = vec![0x55u8; 10_000];
        bytes.extend(states_frames(&mut vehicle, &[(1, sample_state(0.0))]));
        bytes.extend(vec![0xFDu8; 5_000]);
        let mut bridge = MavlinkBridge::new(BridgeConfig::default());
        assert_eq!(observe(&mut bridge, &bytes).len(), 1);
        assert!(bridge.framer.pending() < MAX_FRAME_LEN);
        assert_accounted(&bridge.framer, bridge.drops(), bridge.frames_ok()).expect("accounting");
    }

    #[test]
    fn sequence_numbers_count_up_and_wrap() {
        let mut fc = MavlinkBridge::new(BridgeConfig::default());
        let mut out = Vec::new();
        for _ in 0..257 {
            out.clear();
            fc.encode_heartbeat(false, &mut out);
        }
        assert_eq!(out[4], 0);
        assert_eq!(fc.sender.seq, 1);
    }

    // ---- fuzzing -------------------------------------------------------------------------

    /// Cases per fuzz test: `PROPTEST_CASES`, else 2000 so that a normal run stays quick.
    fn fuzz_config() -> ProptestConfig {
        let cases = std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(2000);
        ProptestConfig {
            cases,
            failure_persistence: None,
            ..ProptestConfig::default()
        }
    }

    /// Every byte fed is skipped, part of a checked frame, a refused candidate's magic, or
    /// pending; and every frame or candidate ended in exactly one outcome.
    fn assert_accounted(
        framer: &Framer,
        drops: &DropCounts,
        frames_ok: u64,
    ) -> Result<(), TestCaseError> {
        let bytes =
            drops.bytes_skipped + framer.frame_bytes + framer.rejected + framer.pending() as u64;
        prop_assert_eq!(bytes, framer.bytes_in, "bytes unaccounted: {:?}", drops);
        prop_assert_eq!(
            drops.total() + frames_ok,
            framer.frames_valid + framer.rejected,
            "outcomes unaccounted: {:?}",
            drops
        );
        prop_assert!(framer.pending() < MAX_FRAME_LEN);
        Ok(())
    }

    fn run_fuzz<S: Strategy>(
        name: &str,
        strategy: S,
        test: impl Fn(S::Value) -> Result<(), TestCaseError>,
    ) {
        let config = fuzz_config();
        let cases = config.cases;
        let ran = std::cell::Cell::new(0u64);
        let result = TestRunner::new(config).run(&strategy, |v| {
            ran.set(ran.get() + 1);
            test(v)
        });
        if let Err(e) = result {
            panic!("{name}: {e}");
        }
        eprintln!(
            "{name}: {cases} cases passed ({} runs with shrinking)",
            ran.get()
        );
    }

    /// Feeds `bytes` to both ends in chunks of the given sizes, checking the invariants after
    /// every chunk; returns what each end accepted.
    fn feed_both(
        bridge: &mut MavlinkBridge,
        vehicle: &mut MavlinkVehicle,
        bytes: &[u8],
        chunks: &[usize],
    ) -> Result<(Vec<Observation>, Vec<ActuatorFrame>), TestCaseError> {
        let (mut states, mut actuators) = (Vec::new(), Vec::new());
        let mut rest = bytes;
        let mut sizes = chunks.iter().cycle();
        while !rest.is_empty() {
            let n = (*sizes.next().unwrap_or(&usize::MAX)).clamp(1, rest.len());
            let (chunk, tail) = rest.split_at(n);
            rest = tail;
            bridge.feed(chunk, &mut |o| states.push(o));
            vehicle.feed(chunk, &mut |a| actuators.push(a));
            assert_accounted(&bridge.framer, bridge.drops(), bridge.frames_ok())?;
            assert_accounted(&vehicle.framer, vehicle.drops(), vehicle.frames_ok())?;
        }
        for o in &states {
            prop_assert!(plausible(&o.state), "implausible state accepted: {:?}", o);
        }
        for a in &actuators {
            prop_assert!(a.controls.iter().all(|c| c.is_finite()));
        }
        Ok((states, actuators))
    }

    fn byte_soup() -> impl Strategy<Value = Vec<u8>> {
        // Magic bytes and message ids in use are common, so that candidates get far.
        let byte = prop_oneof![
            6 => any::<u8>(),
            2 => Just(MAGIC),
            1 => Just(0u8),
            1 => Just(115u8),
            1 => Just(93u8),
            1 => Just(1u8),
        ];
        prop::collection::vec(byte, 0..3000)
    }

    #[test]
    fn fuzz_arbitrary_bytes_never_panic_and_are_all_accounted_for() {
        let strategy = (
            byte_soup(),
            prop::collection::vec(1usize..700, 1..8),
            any::<bool>(),
        );
        run_fuzz("arbitrary bytes", strategy, |(bytes, chunks, flush)| {
            let mut bridge = MavlinkBridge::new(BridgeConfig::default());
            let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
            feed_both(&mut bridge, &mut vehicle, &bytes, &chunks)?;
            if flush {
                feed_both(
                    &mut bridge,
                    &mut vehicle,
                    &[0; MAX_FRAME_LEN],
                    &[MAX_FRAME_LEN],
                )?;
                prop_assert_eq!(bridge.framer.pending(), 0);
            }
            Ok(())
        });
    }

    /// What a fuzzed frame is.
    #[derive(Debug, Clone, Copy)]
    enum Kind {
        /// HIL_STATE_QUATERNION from the peer (sysid 2).
        Hil,
        /// ODOMETRY from the peer.
        Odometry,
        /// A state from sysid 3.
        Stranger,
        /// A state with a NaN angle.
        NanState,
        /// A state at time 0, stale unless it comes first.
        Stale,
        /// HIL_ACTUATOR_CONTROLS from flight controller 1 or 7.
        Controls(bool),
        /// HEARTBEAT from flight controller 1.
        Heartbeat,
    }

    #[derive(Debug, Clone)]
    enum Damage {
        None,
        /// XOR the byte at this index (mod length) with a non-zero value.
        Flip(usize, u8),
        /// Keep only this many bytes (mod length).
        Truncate(usize),
    }

    fn kind() -> impl Strategy<Value = Kind> {
        prop_oneof![
            4 => Just(Kind::Hil),
            2 => Just(Kind::Odometry),
            1 => Just(Kind::Stranger),
            1 => Just(Kind::NanState),
            1 => Just(Kind::Stale),
            3 => any::<bool>().prop_map(Kind::Controls),
            1 => Just(Kind::Heartbeat),
        ]
    }

    fn damage() -> impl Strategy<Value = Damage> {
        prop_oneof![
            3 => Just(Damage::None),
            1 => (any::<usize>(), 1u8..=255).prop_map(|(i, x)| Damage::Flip(i, x)),
            1 => any::<usize>().prop_map(Damage::Truncate),
        ]
    }

    fn garbage() -> impl Strategy<Value = Vec<u8>> {
        prop_oneof![
            3 => Just(Vec::new()),
            1 => prop::collection::vec(any::<u8>(), 1..40),
            1 => prop::collection::vec(prop_oneof![Just(MAGIC), any::<u8>()], 1..12),
        ]
    }

    /// One fuzzed frame as sent, and whether it went out intact.
    struct Sent {
        kind: Kind,
        time_usec: u64,
        sysid: u8,
        intact: bool,
        /// Where the frame begins in the stream.
        at: u64,
    }

    #[test]
    fn fuzz_damaged_frames_never_panic_and_every_intact_frame_is_accepted_or_counted() {
        let frames = prop::collection::vec((kind(), damage(), garbage(), -50f64..50.0), 0..14);
        let strategy = (frames, prop::collection::vec(1usize..400, 1..8));
        run_fuzz("damaged frames", strategy, |(frames, chunks)| {
            let mut peer = MavlinkVehicle::new(VehicleConfig::default());
            let mut peer_odo = MavlinkVehicle::new(VehicleConfig {
                odometry: true,
                ..VehicleConfig::default()
            });
            let mut stranger = MavlinkVehicle::new(VehicleConfig {
                sysid: 3,
                ..VehicleConfig::default()
            });
            let mut fc = [1, 7].map(|sysid| {
                MavlinkBridge::new(BridgeConfig {
                    sysid,
                    ..BridgeConfig::default()
                })
            });
            let mut stream = Vec::new();
            let mut sent = Vec::new();
            for (i, (kind, damage, junk, k)) in frames.into_iter().enumerate() {
                stream.extend(junk);
                let time_usec = 1000 * (i as u64 + 1);
                let mut s = sample_state(k);
                let mut frame = Vec::new();
                let sysid = match kind {
                    Kind::Hil => {
                        peer.encode_state(time_usec, &s, &mut frame);
                        2
                    }
                    Kind::Odometry => {
                        peer_odo.encode_state(time_usec, &s, &mut frame);
                        2
                    }
                    Kind::Stranger => {
                        stranger.encode_state(time_usec, &s, &mut frame);
                        3
                    }
                    Kind::NanState => {
                        s[6] = f64::NAN;
                        peer.encode_state(time_usec, &s, &mut frame);
                        2
                    }
                    Kind::Stale => {
                        peer.encode_state(0, &s, &mut frame);
                        2
                    }
                    Kind::Controls(seven) => {
                        let omega = [0.1, 0.2, 0.3, 0.4].map(|u| (u + k / 100.0) * OMEGA_MAX);
                        fc[usize::from(seven)]
                            .encode_actuation(&armed(omega, time_usec), &mut frame);
                        if seven { 7 } else { 1 }
                    }
                    Kind::Heartbeat => {
                        fc[0].encode_heartbeat(true, &mut frame);
                        1
                    }
                };
                let time_usec = if matches!(kind, Kind::Stale) {
                    0
                } else {
                    time_usec
                };
                let intact = match damage {
                    Damage::None => true,
                    Damage::Flip(at, x) => {
                        let at = at % frame.len();
                        frame[at] ^= x;
                        false
                    }
                    Damage::Truncate(n) => {
                        frame.truncate(n % frame.len());
                        false
                    }
                };
                let at = stream.len() as u64;
                stream.extend(frame);
                sent.push(Sent {
                    kind,
                    time_usec,
                    sysid,
                    intact,
                    at,
                });
            }

            // The bridge listens to sysid 2; the vehicle locks onto the first controller.
            let mut bridge = MavlinkBridge::new(BridgeConfig {
                peer_sysid: Some(2),
                ..BridgeConfig::default()
            });
            let mut vehicle = MavlinkVehicle::new(VehicleConfig::default());
            let (states, actuators) = feed_both(&mut bridge, &mut vehicle, &stream, &chunks)?;
            // Zeros complete any candidate still waiting, so nothing is left pending.
            let flush = [0u8; MAX_FRAME_LEN];
            // Frames behind a damaged frame's claimed span come out only now.
            let (more_states, more_actuators) =
                feed_both(&mut bridge, &mut vehicle, &flush, &[MAX_FRAME_LEN])?;
            let states = [states, more_states].concat();
            let actuators = [actuators, more_actuators].concat();
            prop_assert_eq!(bridge.framer.pending(), 0);
            prop_assert_eq!(vehicle.framer.pending(), 0);

            // What an ideal receiver accepts from the intact frames alone.
            let mut want_states = Vec::new();
            let mut last = None;
            for s in sent.iter().filter(|s| s.intact) {
                let state = matches!(s.kind, Kind::Hil | Kind::Odometry | Kind::Stale);
                if state && last.is_none_or(|t| s.time_usec > t) {
                    want_states.push(s.time_usec);
                    last = Some(s.time_usec);
                }
            }
            let mut want_actuators = Vec::new();
            let mut lock = None;
            for s in sent
                .iter()
                .filter(|s| s.intact && matches!(s.kind, Kind::Controls(_)))
            {
                if lock.is_none_or(|l| l == s.sysid) {
                    want_actuators.push(s.time_usec);
                    lock = Some(s.sysid);
                }
            }
            let intact = sent.iter().filter(|s| s.intact).count() as u64;
            let intact_times: Vec<u64> = sent
                .iter()
                .filter(|s| s.intact)
                .map(|s| s.time_usec)
                .collect();
            // A damaged frame passes its CRC by chance once in 65 536 (a changed length moves
            // the CRC); such a phantom may swallow intact frames, so then only the
            // accounting above is checked. A phantom swallowing a frame of its own length
            // leaves every count as it was (a million cases found some): where the valid
            // frames began tells it apart.
            let intact_at: Vec<u64> = sent.iter().filter(|s| s.intact).map(|s| s.at).collect();
            let no_phantom = |framer: &Framer, times: &[u64]| {
                framer.frames_valid == intact
                    && framer.valid_starts == intact_at
                    && times.iter().all(|t| intact_times.contains(t))
            };
            let got: Vec<u64> = states.iter().map(|o| o.time_usec).collect();
            if no_phantom(&bridge.framer, &got) {
                prop_assert_eq!(got, want_states);
            }
            let got: Vec<u64> = actuators.iter().map(|a| a.time_usec).collect();
            if no_phantom(&vehicle.framer, &got) {
                prop_assert_eq!(got, want_actuators);
            }
            Ok(())
        });
    }
}
#[cfg(test)]
mod dbg {
    use super::*;
    #[test]
    fn dbg_case() {
        let mut peer = MavlinkVehicle::new(VehicleConfig::default());
        let mut peer_odo = MavlinkVehicle::new(VehicleConfig {
            odometry: true,
            ..VehicleConfig::default()
        });
        let mut fc = MavlinkBridge::new(BridgeConfig::default());
        let st = |k: f64| {
            let mut s = [0.0f64; 12];
            s[0] = 1.0 + k;
            s[1] = -2.0 * k;
            s[2] = 3.0 + 0.5 * k;
            s[3] = 0.4;
            s[4] = -0.3 * k;
            s[5] = 1.2;
            s[6] = 0.1 * k;
            s[7] = -0.2;
            s[8] = 0.3 + 0.01 * k;
            s[9] = 0.5;
            s[10] = -0.25;
            s[11] = 0.125 * k;
            s
        };
        let mut stream = Vec::new();
        peer.encode_state(1000, &st(0.0), &mut stream);
        fc.encode_actuation(
            &Actuation {
                time_usec: 2000,
                omega: [1.0; 4],
                omega_max: 300.0,
                armed: true,
                lockstep: true,
            },
            &mut stream,
        );
        let mut s = st(0.0);
        s[6] = f64::NAN;
        peer.encode_state(3000, &s, &mut stream);
        let mut f = Vec::new();
        peer.encode_state(4000, &st(44.875307910065715), &mut f);
        println!("hil len {}", f.len());
        f.truncate((16409473308752722085usize) % f.len());
        println!("trunc to {}: {:02x?}", f.len(), f);
        stream.extend(f);
        stream.extend([176, 229, 253]);
        let mut o = Vec::new();
        peer_odo.encode_state(5000, &st(0.0), &mut o);
        println!("odo {:02x?}", &o[..12]);
        stream.extend(o);
        stream.extend([0u8; MAX_FRAME_LEN]);
        let mut b = MavlinkBridge::new(BridgeConfig {
            peer_sysid: Some(2),
            ..BridgeConfig::default()
        });
        for c in stream.chunks(1) {
            b.feed(c, &mut |o| println!("obs {}", o.time_usec));
        }
        println!(
            "{:?} valid {} rej {}",
            b.drops(),
            b.framer.frames_valid,
            b.framer.rejected
        );
    }
}
