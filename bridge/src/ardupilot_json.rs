//! ArduPilot's SITL "JSON" interface, both ends of it.
//!
//! The bridge plays ArduPilot ([`ApJsonBridge`]): it sends servo packets and reads the vehicle
//! state back. `hil vehicle` and the tests play the physics backend ([`ApJsonPhysics`]): they
//! read servo packets and answer each with one state. The wire format follows ArduPilot's own
//! description, `libraries/SITL/examples/JSON/readme.md`, and its implementation,
//! `libraries/SITL/SIM_JSON.h` / `SIM_JSON.cpp`:
//!
//! * ArduPilot → physics: a binary UDP packet, little endian, no padding:
//!   `uint16 magic = 18458, uint16 frame_rate, uint32 frame_count, uint16 pwm[16]` (40 bytes).
//!   With `SERVO_32_ENABLE = 1` ArduPilot sends a 72-byte variant with magic 29569 and 32
//!   channels instead; this module sends only the 16-channel packet and refuses the other.
//!   `frame_count` counts packets; a physics backend steps once per new count and ignores
//!   repeats (ArduPilot resends the same count when no state comes back).
//! * physics → ArduPilot: one JSON object as text, preceded and terminated by `"\n"`, with the
//!   required fields `timestamp` (s, absolute physics time), `imu.gyro` (rad/s, body FRD),
//!   `imu.accel_body` (m/s², body FRD, specific force), `position` (m, NED), `velocity` (m/s,
//!   NED) and one of `attitude` (roll, pitch, yaw in rad) or `quaternion` (q1..q4 = w, x, y, z);
//!   when both are present the quaternion is used. The order of fields does not matter and the
//!   optional fields (`rng_1`..`rng_6`, `windvane`, `velocity_wind`, `airspeed`, `rc`,
//!   `battery`, `motor`, ...) are ignored here, as is anything unknown.
//!
//! A newer revision of the readme (the one whose `SIM_JSON.h` parses with `AP_JSON_FieldParser`)
//! also allows short keys (`t`, `g`, `p`, ...) and a `*XXXX` CRC suffix for serial links.
//! Neither is supported here: a packet with only short keys lacks the required fields
//! ([`Drop::Malformed`]); with a suffix, the object before it is read (the CRC unchecked) and the
//! suffix counts as a malformed record of its own.
//!
//! Conversion to our model frame (z up, body x toward rotor 1, y toward rotor 4, Z-Y-X Euler
//! angles): n = x, e = −y, d = −z; roll = φ, pitch = −θ, yaw = −ψ; (p, q, r) = (φ̇, −θ̇, −ψ̇).
//! PWM is 1000 + 1000·Ω/Ω_max µs, rotor i+1 on channel i, so Ω travels quantised to Ω_max/1000.
//!
//! The state text is parsed by a small strict JSON reader in this file rather than serde_json:
//! serde_json's default float parsing is not correctly rounded (about a third of random f64 come
//! back one ulp off unless its `float_roundtrip` feature is on somewhere in the build), and a
//! state must come back bit for bit. The reader also tells a missing value (`null`, `NaN`,
//! `Infinity`, an overflowing number → [`Drop::BadValue`]) from broken text
//! ([`Drop::Malformed`]), and it allocates nothing.

use std::io::Write as _;

use crate::observation::{Actuation, Drop, DropCounts, Observation, plausible};

/// The magic of the 16-channel servo packet, the only one accepted.
pub const SERVO_MAGIC: u16 = 18458;
/// The magic of ArduPilot's 32-channel servo packet (`SERVO_32_ENABLE = 1`, 72 bytes). Not
/// accepted: a 32-channel packet is [`Drop::Malformed`].
pub const SERVO_MAGIC_32: u16 = 29569;
/// Bytes of a 16-channel servo packet.
pub const SERVO_PACKET_LEN: usize = 40;
/// Servo channels of the packet.
pub const SERVO_CHANNELS: usize = 16;
/// PWM of a stopped motor (µs).
pub const PWM_MIN: u16 = 1000;
/// PWM of a motor at Ω_max (µs).
pub const PWM_MAX: u16 = 2000;
/// The longest state record the bridge buffers; longer ones are [`Drop::TooLong`]. A full state
/// with every optional field of the readme is well under 1 KiB.
pub const MAX_RECORD: usize = 4096;
/// Beyond this the physics time is not a simulation run (s); also keeps µs inside `u64`.
pub const MAX_TIMESTAMP_S: f64 = 1e9;
/// Beyond this an Euler angle has lost its meaning (rad): f64 spacing there is ~1e-13 rad, but
/// no simulation accumulates a thousand radians of roll.
pub const MAX_ABS_ANGLE: f64 = 1e3;
/// Beyond this the specific force is not a quadrotor's (m/s², ~1000 g).
pub const MAX_ABS_ACCEL: f64 = 1e4;
/// A quaternion shorter than this has no direction worth normalising.
const MIN_QUATERNION_NORM: f64 = 1e-6;
/// Nesting the reader follows inside unknown fields before it gives up (Malformed); keeps the
/// recursion shallow whatever the input.
const MAX_DEPTH: u32 = 64;

// ---------------------------------------------------------------------------------------------
// Frames: model (z up, FLU-like body) <-> NED/FRD. Kept here and private, so this codec does not
// depend on the shared frames module while that one is being written.

/// The NED/FRD view of a model state.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ned {
    position: [f64; 3],
    velocity: [f64; 3],
    /// roll, pitch, yaw (rad), Z-Y-X.
    euler: [f64; 3],
    /// p, q, r (rad/s) about body FRD.
    gyro: [f64; 3],
}

fn ned_of_model(s: &[f64; 12]) -> Ned {
    Ned {
        position: [s[0], -s[1], -s[2]],
        velocity: [s[3], -s[4], -s[5]],
        euler: [s[6], -s[7], -s[8]],
        gyro: [s[9], -s[10], -s[11]],
    }
}

fn model_of_ned(n: &Ned) -> [f64; 12] {
    let [pn, pe, pd] = n.position;
    let [vn, ve, vd] = n.velocity;
    let [roll, pitch, yaw] = n.euler;
    let [p, q, r] = n.gyro;
    [pn, -pe, -pd, vn, -ve, -vd, roll, -pitch, -yaw, p, -q, -r]
}

/// (w, x, y, z) of the Z-Y-X rotation by `[roll, pitch, yaw]`, body to NED.
fn quaternion_of_euler([roll, pitch, yaw]: [f64; 3]) -> [f64; 4] {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// `[roll, pitch, yaw]` of a unit quaternion (w, x, y, z); pitch in [−π/2, π/2].
fn euler_of_quaternion([w, x, y, z]: [f64; 4]) -> [f64; 3] {
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    // Rounding can push a unit quaternion's sine just past ±1 at ±90° pitch.
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

// ---------------------------------------------------------------------------------------------
// Servo packet.

/// One decoded 16-channel servo packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoPacket {
    /// The step rate ArduPilot asks for (Hz); a physics backend may ignore it.
    pub frame_rate: u16,
    /// Counts packets; repeats mean "no state came back, here it is again".
    pub frame_count: u32,
    /// Servo outputs (µs), 1000..2000 for motors.
    pub pwm: [u16; SERVO_CHANNELS],
}

impl ServoPacket {
    /// Rotor speeds of rotors 1–4 (channels 0–3): `(pwm − 1000)/1000` clamped to [0, 1], times
    /// `omega_max`.
    pub fn omega(&self, omega_max: f64) -> [f64; 4] {
        let mut omega = [0.0; 4];
        for (w, &pwm) in omega.iter_mut().zip(&self.pwm) {
            *w = ((f64::from(pwm) - f64::from(PWM_MIN)) / 1000.0).clamp(0.0, 1.0) * omega_max;
        }
        omega
    }

    /// Exactly 40 bytes starting with the magic 18458, else [`Drop::Malformed`].
    pub fn decode(bytes: &[u8]) -> Result<ServoPacket, Drop> {
        let b: &[u8; SERVO_PACKET_LEN] = bytes.try_into().map_err(|_| Drop::Malformed)?;
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        if u16_at(0) != SERVO_MAGIC {
            return Err(Drop::Malformed);
        }
        let mut pwm = [0u16; SERVO_CHANNELS];
        for (k, p) in pwm.iter_mut().enumerate() {
            *p = u16_at(8 + 2 * k);
        }
        Ok(ServoPacket {
            frame_rate: u16_at(2),
            frame_count: u32::from_le_bytes([b[4], b[5], b[6], b[7]]),
            pwm,
        })
    }

    /// The 40 bytes of this packet, as ArduPilot lays out its `servo_packet` struct.
    pub fn encode(&self) -> [u8; SERVO_PACKET_LEN] {
        let mut b = [0u8; SERVO_PACKET_LEN];
        b[0..2].copy_from_slice(&SERVO_MAGIC.to_le_bytes());
        b[2..4].copy_from_slice(&self.frame_rate.to_le_bytes());
        b[4..8].copy_from_slice(&self.frame_count.to_le_bytes());
        for (chunk, p) in b[8..].chunks_exact_mut(2).zip(&self.pwm) {
            chunk.copy_from_slice(&p.to_le_bytes());
        }
        b
    }
}

/// PWM for rotor speed `omega`: whole µs, rounded. Anything that is not a number, or a limit that
/// cannot normalise, stops the motor, the one safe reading of a bad command.
fn pwm_of_omega(omega: f64, omega_max: f64) -> u16 {
    if !(omega.is_finite() && omega_max.is_finite() && omega_max > 0.0) {
        return PWM_MIN;
    }
    let fraction = (omega / omega_max).clamp(0.0, 1.0);
    // In [0, 1000] after the clamp, so the cast is exact.
    PWM_MIN + (1000.0 * fraction).round() as u16
}

// ---------------------------------------------------------------------------------------------
// Bridge side.

/// The bridge's end: plays ArduPilot. Encodes servo packets, reads JSON states back.
#[derive(Debug, Clone)]
pub struct ApJsonBridge {
    frame_rate: u16,
    frame_count: u32,
    /// The record being received; capacity [`MAX_RECORD`], reserved once.
    record: Vec<u8>,
    /// `{` nesting of the record outside strings; the record is complete when it returns to 0.
    depth: u32,
    in_string: bool,
    escaped: bool,
    /// The record outgrew [`MAX_RECORD`]; its bytes are skipped until it ends.
    overflow: bool,
    last_time_usec: Option<u64>,
    drops: DropCounts,
    states_ok: u64,
}

impl ApJsonBridge {
    /// A bridge asking the physics for `frame_rate_hz` steps a second (the packet's
    /// `frame_rate`, ArduPilot's `SIM_RATE_HZ`).
    pub fn new(frame_rate_hz: u16) -> Self {
        Self {
            frame_rate: frame_rate_hz,
            frame_count: 0,
            record: Vec::with_capacity(MAX_RECORD),
            depth: 0,
            in_string: false,
            escaped: false,
            overflow: false,
            last_time_usec: None,
            drops: DropCounts::default(),
            states_ok: 0,
        }
    }

    /// The 40-byte servo packet for `a`: rotor i+1 on channel i at 1000 + 1000·Ω/Ω_max µs, the
    /// other channels 1000; all 1000 when disarmed. `frame_count` starts at 0 and increments
    /// with every packet (this one or [`ApJsonBridge::encode_idle`]), so a physics backend that
    /// ignores repeated counts steps once per packet.
    pub fn encode_servos(&mut self, a: &Actuation) -> [u8; SERVO_PACKET_LEN] {
        let mut pwm = [PWM_MIN; SERVO_CHANNELS];
        if a.armed {
            for (p, &w) in pwm.iter_mut().zip(&a.omega) {
                *p = pwm_of_omega(w, a.omega_max);
            }
        }
        self.packet(pwm)
    }

    /// PWM 1000 on every channel: what the bridge sends first, to start the physics (it only
    /// answers packets), and while disarmed.
    pub fn encode_idle(&mut self) -> [u8; SERVO_PACKET_LEN] {
        self.packet([PWM_MIN; SERVO_CHANNELS])
    }

    fn packet(&mut self, pwm: [u16; SERVO_CHANNELS]) -> [u8; SERVO_PACKET_LEN] {
        let p = ServoPacket {
            frame_rate: self.frame_rate,
            frame_count: self.frame_count,
            pwm,
        };
        // Wraps after 2^32 packets (124 days at 400 Hz), as ArduPilot's uint32 counter does.
        self.frame_count = self.frame_count.wrapping_add(1);
        p.encode()
    }

    /// Feeds received bytes: a datagram (one object, usually wrapped in newlines) or any piece
    /// of a stream. A record ends at a newline or where its top-level object closes, and text
    /// before a top-level `{` is a record of its own, so objects split across calls, several in
    /// one call, and a datagram without newlines, even after garbage, all work. Each
    /// valid state goes to `on_state` in the model frame, `time_usec = round(timestamp·1e6)`.
    /// Dropped records are counted by reason (see [`ApJsonBridge::drops`]); whitespace-only
    /// records (the empty line between `"\n"`s) are not records. Never panics.
    pub fn feed(&mut self, bytes: &[u8], on_state: &mut dyn FnMut(Observation)) {
        for &b in bytes {
            if b == b'\n' {
                // ArduPilot splits on newlines too: a raw newline is never inside valid JSON
                // text of one record, so it always ends one, even a broken one.
                self.end_record(on_state);
                continue;
            }
            if b == b'{'
                && self.depth == 0
                && !self.in_string
                && (self.overflow || !self.record.iter().all(|b| is_ws(*b)))
            {
                // A new object starts: what came before it (a torn datagram, noise) is dropped
                // on its own instead of spoiling the object.
                self.end_record(on_state);
            }
            if self.overflow {
                self.drops.bytes_skipped += 1;
            } else if self.record.len() < MAX_RECORD {
                self.record.push(b);
            } else {
                self.drops.count(Drop::TooLong);
                self.drops.bytes_skipped += self.record.len() as u64 + 1;
                self.record.clear();
                self.overflow = true;
            }
            // Track strings and braces (even while skipping, to find the end of an overlong
            // object) so that a `}` inside a string does not end the record.
            if self.in_string {
                if self.escaped {
                    self.escaped = false;
                } else if b == b'\\' {
                    self.escaped = true;
                } else if b == b'"' {
                    self.in_string = false;
                }
            } else {
                match b {
                    b'"' => self.in_string = true,
                    b'{' => self.depth = self.depth.saturating_add(1),
                    b'}' if self.depth > 0 => {
                        self.depth -= 1;
                        if self.depth == 0 {
                            self.end_record(on_state);
                        }
                    }
                    _ => {}
                }
            }
        }
    }

    /// Ends a datagram fed with [`ApJsonBridge::feed`]: a record it left open (a torn or
    /// unterminated object, trailing noise) is dropped now (Malformed, or nothing if it was only
    /// whitespace) instead of running on into the next datagram, where it would swallow a state
    /// sent without a leading newline. Call it after every datagram of a datagram link (UDP); a
    /// byte stream (serial) has no such boundary.
    /// After the physics went silent: its next state may start a new clock (a restarted
    /// backend counts from 0 again), so the next time stamp is taken whatever it is.
    pub fn restart_clock(&mut self) {
        self.last_time_usec = None;
    }

    pub fn end_datagram(&mut self, on_state: &mut dyn FnMut(Observation)) {
        self.end_record(on_state);
    }

    fn end_record(&mut self, on_state: &mut dyn FnMut(Observation)) {
        if !self.overflow && !self.record.iter().all(|b| is_ws(*b)) {
            match decode_state(&self.record) {
                Ok((time_usec, state)) => {
                    if self.last_time_usec.is_some_and(|last| time_usec <= last) {
                        self.drops.count(Drop::StaleTime);
                    } else {
                        self.last_time_usec = Some(time_usec);
                        self.states_ok += 1;
                        on_state(Observation { time_usec, state });
                    }
                }
                Err(why) => self.drops.count(why),
            }
        }
        self.record.clear();
        self.depth = 0;
        self.in_string = false;
        self.escaped = false;
        self.overflow = false;
    }

    /// Records dropped, by reason. `bytes_skipped` counts the bytes of overlong records.
    pub fn drops(&self) -> &DropCounts {
        &self.drops
    }

    /// States passed to `on_state`.
    pub fn states_ok(&self) -> u64 {
        self.states_ok
    }
}

/// The fields of one state record, as read (before any check of their values).
#[derive(Debug, Default)]
struct WireState {
    timestamp: Option<f64>,
    gyro: Option<[f64; 3]>,
    accel_body: Option<[f64; 3]>,
    position: Option<[f64; 3]>,
    velocity: Option<[f64; 3]>,
    attitude: Option<[f64; 3]>,
    quaternion: Option<[f64; 4]>,
}

/// A repeated field is ambiguous (which one did the sender mean?), so it is refused.
fn set_once<T>(slot: &mut Option<T>, value: T) -> Result<(), Drop> {
    if slot.is_some() {
        return Err(Drop::Malformed);
    }
    *slot = Some(value);
    Ok(())
}

fn read_record(text: &[u8]) -> Result<WireState, Drop> {
    let mut w = WireState::default();
    let mut seen_imu = false;
    let mut p = Reader { s: text, i: 0 };
    p.ws();
    p.object(|p, key| match key {
        b"timestamp" => {
            let t = p.number()?;
            set_once(&mut w.timestamp, t)
        }
        b"imu" => {
            if seen_imu {
                return Err(Drop::Malformed);
            }
            seen_imu = true;
            if p.null() {
                // A missing IMU: the state is present but has no value.
                set_once(&mut w.gyro, [f64::NAN; 3])?;
                return set_once(&mut w.accel_body, [f64::NAN; 3]);
            }
            p.object(|p, key| match key {
                b"gyro" => {
                    let v = p.numbers()?;
                    set_once(&mut w.gyro, v)
                }
                b"accel_body" => {
                    let v = p.numbers()?;
                    set_once(&mut w.accel_body, v)
                }
                _ => p.skip(2),
            })
        }
        b"position" => {
            let v = p.numbers()?;
            set_once(&mut w.position, v)
        }
        b"velocity" => {
            let v = p.numbers()?;
            set_once(&mut w.velocity, v)
        }
        b"attitude" => {
            let v = p.numbers()?;
            set_once(&mut w.attitude, v)
        }
        b"quaternion" => {
            let v = p.numbers()?;
            set_once(&mut w.quaternion, v)
        }
        _ => p.skip(1),
    })?;
    p.ws();
    if p.i != text.len() {
        return Err(Drop::Malformed);
    }
    Ok(w)
}

/// One record to (time µs, model state), or why not.
fn decode_state(text: &[u8]) -> Result<(u64, [f64; 12]), Drop> {
    let w = read_record(text)?;
    let (Some(t), Some(gyro), Some(accel), Some(position), Some(velocity)) =
        (w.timestamp, w.gyro, w.accel_body, w.position, w.velocity)
    else {
        return Err(Drop::Malformed);
    };
    // ArduPilot prefers the quaternion when both are sent.
    let euler = match (w.quaternion, w.attitude) {
        (Some(q), _) => {
            let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            if !(norm.is_finite() && norm >= MIN_QUATERNION_NORM) {
                return Err(Drop::BadValue);
            }
            euler_of_quaternion(q.map(|c| c / norm))
        }
        (None, Some(e)) => {
            if !e.iter().all(|a| a.is_finite() && a.abs() <= MAX_ABS_ANGLE) {
                return Err(Drop::BadValue);
            }
            e
        }
        (None, None) => return Err(Drop::Malformed),
    };
    if !(t.is_finite() && (0.0..=MAX_TIMESTAMP_S).contains(&t)) {
        return Err(Drop::BadValue);
    }
    if !accel
        .iter()
        .all(|a| a.is_finite() && a.abs() <= MAX_ABS_ACCEL)
    {
        return Err(Drop::BadValue);
    }
    let state = model_of_ned(&Ned {
        position,
        velocity,
        euler,
        gyro,
    });
    if !plausible(&state) {
        return Err(Drop::BadValue);
    }
    // t in [0, 1e9] s, so the µs fit a u64 with room to spare.
    Ok(((t * 1e6).round() as u64, state))
}

fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n')
}

/// A strict JSON reader (RFC 8259) over one record. It only reads what a state needs and skips
/// (while checking) everything else. Two leniencies, both for physics backends written in
/// Python, whose `json.dumps` writes them: `NaN`, `Infinity` and `-Infinity` read as the
/// non-finite numbers they mean, and `null` where a number is expected reads as NaN, so both
/// come out as [`Drop::BadValue`] rather than as broken text.
struct Reader<'a> {
    s: &'a [u8],
    i: usize,
}

impl<'a> Reader<'a> {
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }

    fn bump(&mut self) -> Option<u8> {
        let b = self.peek()?;
        self.i += 1;
        Some(b)
    }

    fn ws(&mut self) {
        while self.peek().is_some_and(is_ws) {
            self.i += 1;
        }
    }

    fn expect(&mut self, b: u8) -> Result<(), Drop> {
        if self.bump() == Some(b) {
            Ok(())
        } else {
            Err(Drop::Malformed)
        }
    }

    /// Consumes `word` if the input continues with it.
    fn literal(&mut self, word: &[u8]) -> bool {
        let found = self
            .s
            .get(self.i..)
            .is_some_and(|rest| rest.starts_with(word));
        if found {
            self.i += word.len();
        }
        found
    }

    fn null(&mut self) -> bool {
        self.literal(b"null")
    }

    /// An object; `member` reads each value, given its raw key (escapes are not decoded: a key
    /// spelled with escapes is not one of ours, as for ArduPilot's own parser).
    fn object(
        &mut self,
        mut member: impl FnMut(&mut Self, &'a [u8]) -> Result<(), Drop>,
    ) -> Result<(), Drop> {
        self.expect(b'{')?;
        self.ws();
        if self.peek() == Some(b'}') {
            self.i += 1;
            return Ok(());
        }
        loop {
            self.ws();
            let key = self.string()?;
            self.ws();
            self.expect(b':')?;
            self.ws();
            member(self, key)?;
            self.ws();
            match self.bump() {
                Some(b',') => {}
                Some(b'}') => return Ok(()),
                _ => return Err(Drop::Malformed),
            }
        }
    }

    /// A string's raw content between the quotes, checked: valid escapes, no control
    /// characters, UTF-8.
    fn string(&mut self) -> Result<&'a [u8], Drop> {
        self.expect(b'"')?;
        let start = self.i;
        loop {
            match self.bump().ok_or(Drop::Malformed)? {
                b'"' => break,
                b'\\' => match self.bump().ok_or(Drop::Malformed)? {
                    b'"' | b'\\' | b'/' | b'b' | b'f' | b'n' | b'r' | b't' => {}
                    b'u' => {
                        for _ in 0..4 {
                            if !self.bump().is_some_and(|h| h.is_ascii_hexdigit()) {
                                return Err(Drop::Malformed);
                            }
                        }
                    }
                    _ => return Err(Drop::Malformed),
                },
                0x00..=0x1f => return Err(Drop::Malformed),
                _ => {}
            }
        }
        let raw = self.s.get(start..self.i - 1).ok_or(Drop::Malformed)?;
        std::str::from_utf8(raw).map_err(|_| Drop::Malformed)?;
        Ok(raw)
    }

    fn digits(&mut self) -> usize {
        let start = self.i;
        while self.peek().is_some_and(|b| b.is_ascii_digit()) {
            self.i += 1;
        }
        self.i - start
    }

    /// A number, correctly rounded to f64 (an overflow reads as ±inf); `null`, `NaN`,
    /// `Infinity`, `-Infinity` read as the non-finite values they stand for.
    fn number(&mut self) -> Result<f64, Drop> {
        if self.null() || self.literal(b"NaN") {
            return Ok(f64::NAN);
        }
        if self.literal(b"Infinity") {
            return Ok(f64::INFINITY);
        }
        if self.literal(b"-Infinity") {
            return Ok(f64::NEG_INFINITY);
        }
        let start = self.i;
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        match self.peek() {
            Some(b'0') => self.i += 1,
            Some(b'1'..=b'9') => {
                self.digits();
            }
            _ => return Err(Drop::Malformed),
        }
        if self.peek() == Some(b'.') {
            self.i += 1;
            if self.digits() == 0 {
                return Err(Drop::Malformed);
            }
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.i += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.i += 1;
            }
            if self.digits() == 0 {
                return Err(Drop::Malformed);
            }
        }
        // The JSON number grammar checked above is a subset of what `f64::from_str` takes,
        // and `from_str` rounds correctly, which serde_json by default does not.
        let text = self.s.get(start..self.i).ok_or(Drop::Malformed)?;
        std::str::from_utf8(text)
            .ok()
            .and_then(|t| t.parse().ok())
            .ok_or(Drop::Malformed)
    }

    /// An array of exactly `N` numbers; `null` for the whole array reads as `N` NaN.
    fn numbers<const N: usize>(&mut self) -> Result<[f64; N], Drop> {
        if self.null() {
            return Ok([f64::NAN; N]);
        }
        self.expect(b'[')?;
        let mut v = [0.0; N];
        for (k, x) in v.iter_mut().enumerate() {
            self.ws();
            if k > 0 {
                self.expect(b',')?;
                self.ws();
            }
            *x = self.number()?;
        }
        self.ws();
        self.expect(b']')?;
        Ok(v)
    }

    /// Skips any value, checking it; `depth` is its nesting level.
    fn skip(&mut self, depth: u32) -> Result<(), Drop> {
        if depth > MAX_DEPTH {
            return Err(Drop::Malformed);
        }
        match self.peek() {
            Some(b'{') => self.object(|p, _| p.skip(depth + 1)),
            Some(b'[') => {
                self.i += 1;
                self.ws();
                if self.peek() == Some(b']') {
                    self.i += 1;
                    return Ok(());
                }
                loop {
                    self.ws();
                    self.skip(depth + 1)?;
                    self.ws();
                    match self.bump() {
                        Some(b',') => {}
                        Some(b']') => return Ok(()),
                        _ => return Err(Drop::Malformed),
                    }
                }
            }
            Some(b'"') => self.string().map(|_| ()),
            _ if self.literal(b"true") || self.literal(b"false") => Ok(()),
            _ => self.number().map(|_| ()),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Physics side.

/// How [`ApJsonPhysics::encode_state`] sends the attitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AttitudeField {
    /// `"attitude": [roll, pitch, yaw]`, as ArduPilot's example backends do.
    #[default]
    Euler,
    /// `"quaternion": [w, x, y, z]`.
    Quaternion,
}

/// The physics backend's end: reads servo packets, writes JSON states.
#[derive(Debug, Clone, Default)]
pub struct ApJsonPhysics {
    drops: DropCounts,
    last_frame_count: Option<u32>,
    attitude: AttitudeField,
}

impl ApJsonPhysics {
    /// Sends the attitude as Euler angles (`"attitude"`).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sends the attitude as `field` instead.
    pub fn with_attitude(mut self, field: AttitudeField) -> Self {
        self.attitude = field;
        self
    }

    /// The servo packet in `bytes`, if it is one and its `frame_count` advances past the last
    /// one accepted. A repeated (or older) count is [`Drop::StaleTime`]: ArduPilot resends the
    /// same packet when no state came back, and its example backends step only once per count.
    /// After an ArduPilot restart (its count starts again at 0) make a new `ApJsonPhysics`.
    pub fn feed_servos(&mut self, bytes: &[u8]) -> Option<ServoPacket> {
        match ServoPacket::decode(bytes) {
            Ok(p)
                if self
                    .last_frame_count
                    .is_some_and(|last| p.frame_count <= last) =>
            {
                self.drops.count(Drop::StaleTime);
                None
            }
            Ok(p) => {
                self.last_frame_count = Some(p.frame_count);
                Some(p)
            }
            Err(why) => {
                self.drops.count(why);
                None
            }
        }
    }

    /// Appends one state line, `"\n{...}\n"`, for the model `state` at physics time `time_s`:
    /// NED position and velocity, the attitude as chosen, `imu.gyro` from the body rates and
    /// `imu.accel_body` as given (specific force, FRD, m/s²). Numbers are printed so that they
    /// read back bit for bit; a non-finite one is written `null` (JSON has no NaN), which a
    /// reader refuses. Clear `out` first to send one line per datagram. Allocates only if `out`
    /// must grow.
    pub fn encode_state(
        &mut self,
        time_s: f64,
        state: &[f64; 12],
        accel_body_frd: [f64; 3],
        out: &mut Vec<u8>,
    ) {
        let n = ned_of_model(state);
        out.extend_from_slice(b"\n{\"timestamp\":");
        write_number(out, time_s);
        out.extend_from_slice(b",\"imu\":{\"gyro\":");
        write_array(out, &n.gyro);
        out.extend_from_slice(b",\"accel_body\":");
        write_array(out, &accel_body_frd);
        out.extend_from_slice(b"},\"position\":");
        write_array(out, &n.position);
        out.extend_from_slice(b",\"velocity\":");
        write_array(out, &n.velocity);
        match self.attitude {
            AttitudeField::Euler => {
                out.extend_from_slice(b",\"attitude\":");
                write_array(out, &n.euler);
            }
            AttitudeField::Quaternion => {
                out.extend_from_slice(b",\"quaternion\":");
                write_array(out, &quaternion_of_euler(n.euler));
            }
        }
        out.extend_from_slice(b"}\n");
    }

    /// Servo packets dropped, by reason.
    pub fn drops(&self) -> &DropCounts {
        &self.drops
    }
}

fn write_array(out: &mut Vec<u8>, values: &[f64]) {
    out.push(b'[');
    for (k, &v) in values.iter().enumerate() {
        if k > 0 {
            out.push(b',');
        }
        write_number(out, v);
    }
    out.push(b']');
}

/// The shortest text that reads back as exactly `v`. Plain decimals in the usual range; outside
/// it the exponent form, which keeps 1e-300 at 6 bytes instead of 300.
fn write_number(out: &mut Vec<u8>, v: f64) {
    // Writing to a Vec cannot fail; the io::Result carries nothing.
    let _ = if !v.is_finite() {
        out.write_all(b"null")
    } else if v == 0.0 || (1e-5..1e16).contains(&v.abs()) {
        write!(out, "{v}")
    } else {
        write!(out, "{v:e}")
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    const OMEGA_MAX: f64 = 300.829_112_589_772_14;

    fn actuation(omega: [f64; 4], armed: bool) -> Actuation {
        Actuation {
            time_usec: 0,
            omega,
            omega_max: OMEGA_MAX,
            armed,
            lockstep: true,
        }
    }

    /// Feeds `bytes` to `bridge`, returning the states it gave.
    fn feed(bridge: &mut ApJsonBridge, bytes: &[u8]) -> Vec<Observation> {
        let mut got = Vec::new();
        bridge.feed(bytes, &mut |o| got.push(o));
        got
    }

    fn sample_state() -> [f64; 12] {
        [
            1.25, -2.5, 10.125, 0.5, -0.25, 1.0, 0.1, -0.2, 2.5, 0.01, -0.02, 0.3,
        ]
    }

    fn line(physics: &mut ApJsonPhysics, t: f64, s: &[f64; 12]) -> Vec<u8> {
        let mut out = Vec::new();
        physics.encode_state(t, s, [0.1, -0.2, -9.81], &mut out);
        out
    }

    const GOOD: &str = r#"{"timestamp":1.5,"imu":{"gyro":[0.1,0.2,0.3],"accel_body":[0,0,-9.81]},"position":[1,2,-3],"velocity":[0.5,-0.5,0.25],"attitude":[0.01,0.02,0.03]}"#;

    fn with(field: &str, value: &str) -> String {
        // Replaces the value of one top-level field of GOOD.
        let v: serde_json::Value = serde_json::from_str(GOOD).unwrap();
        let mut m = v.as_object().unwrap().clone();
        m.remove(field);
        let rest = serde_json::to_string(&m).unwrap();
        format!("{{\"{field}\":{value},{}", &rest[1..])
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(2.0 * PI);
        d.min(2.0 * PI - d)
    }

    #[test]
    fn a_record_cut_by_the_end_of_a_datagram_does_not_swallow_the_next_datagram() {
        let mut physics = ApJsonPhysics::new();
        let whole = line(&mut physics, 2.0, &sample_state());
        let whole = whole.trim_ascii();
        // A torn datagram, cut inside a string, then a state without the optional newlines.
        let cut = &line(&mut physics, 1.0, &sample_state())[..20];
        let mut stream = ApJsonBridge::new(400);
        assert!(feed(&mut stream, cut).is_empty());
        assert!(
            feed(&mut stream, whole).is_empty(),
            "taken into the open record"
        );
        let mut bridge = ApJsonBridge::new(400);
        assert!(feed(&mut bridge, cut).is_empty());
        bridge.end_datagram(&mut |_| panic!("a state from a cut record"));
        assert_eq!(bridge.drops().malformed, 1);
        assert_eq!(feed(&mut bridge, whole).len(), 1);
        // Whitespace left over is not a record.
        assert!(feed(&mut bridge, b"\n  ").is_empty());
        bridge.end_datagram(&mut |_| panic!("a state from whitespace"));
        assert_eq!(bridge.drops().total(), 1);
    }

    #[test]
    fn servo_packet_is_little_endian_with_magic_rate_count_and_sixteen_channels() {
        let mut bridge = ApJsonBridge::new(400);
        let _ = bridge.encode_idle();
        let b = bridge.encode_servos(&actuation([OMEGA_MAX / 2.0, 0.0, OMEGA_MAX, 30.0], true));
        assert_eq!(b.len(), 40);
        assert_eq!(&b[0..2], &[0x1a, 0x48]); // 18458 = 0x481a
        assert_eq!(&b[2..4], &400u16.to_le_bytes());
        assert_eq!(&b[4..8], &[1, 0, 0, 0]);
        assert_eq!(&b[8..10], &1500u16.to_le_bytes());
        assert_eq!(&b[10..12], &1000u16.to_le_bytes());
        assert_eq!(&b[12..14], &2000u16.to_le_bytes());
        assert_eq!(&b[14..16], &1100u16.to_le_bytes());
        for ch in 4..16 {
            assert_eq!(
                &b[8 + 2 * ch..10 + 2 * ch],
                &1000u16.to_le_bytes(),
                "channel {ch}"
            );
        }
    }

    #[test]
    fn half_omega_max_is_1500_zero_is_1000_and_full_is_2000() {
        let mut bridge = ApJsonBridge::new(400);
        let b = bridge.encode_servos(&actuation([OMEGA_MAX / 2.0, 0.0, OMEGA_MAX, 0.0], true));
        let p = ServoPacket::decode(&b).unwrap();
        assert_eq!(&p.pwm[..4], &[1500, 1000, 2000, 1000]);
    }

    #[test]
    fn disarmed_sends_1000_on_every_channel() {
        let mut bridge = ApJsonBridge::new(400);
        let b = bridge.encode_servos(&actuation([OMEGA_MAX; 4], false));
        assert_eq!(ServoPacket::decode(&b).unwrap().pwm, [1000; 16]);
    }

    #[test]
    fn idle_packet_is_1000_everywhere_and_frame_count_increments_each_packet() {
        let mut bridge = ApJsonBridge::new(250);
        let counts: Vec<u32> = (0..3)
            .map(|k| {
                let b = if k == 1 {
                    bridge.encode_servos(&actuation([100.0; 4], true))
                } else {
                    bridge.encode_idle()
                };
                ServoPacket::decode(&b).unwrap().frame_count
            })
            .collect();
        assert_eq!(counts, [0, 1, 2]);
        let p = ServoPacket::decode(&bridge.encode_idle()).unwrap();
        assert_eq!(p.pwm, [1000; 16]);
        assert_eq!(p.frame_rate, 250);
    }

    #[test]
    fn pwm_quantizes_omega_to_a_thousandth_of_omega_max() {
        let mut bridge = ApJsonBridge::new(400);
        for k in 0..=3000 {
            let w = OMEGA_MAX * f64::from(k) / 3000.0;
            let p = ServoPacket::decode(&bridge.encode_servos(&actuation([w; 4], true))).unwrap();
            let back = p.omega(OMEGA_MAX)[0];
            assert!(
                (back - w).abs() <= OMEGA_MAX / 2000.0 + 1e-12,
                "{w} -> {back}"
            );
        }
    }

    #[test]
    fn out_of_range_or_non_finite_commands_never_leave_1000_to_2000() {
        let mut bridge = ApJsonBridge::new(400);
        let b = bridge.encode_servos(&actuation([-5.0, 1e9, f64::NAN, f64::INFINITY], true));
        assert_eq!(
            &ServoPacket::decode(&b).unwrap().pwm[..4],
            &[1000, 2000, 1000, 1000]
        );
        let mut a = actuation([100.0; 4], true);
        a.omega_max = 0.0;
        assert_eq!(
            ServoPacket::decode(&bridge.encode_servos(&a)).unwrap().pwm,
            [1000; 16]
        );
        a.omega_max = f64::NAN;
        assert_eq!(
            ServoPacket::decode(&bridge.encode_servos(&a)).unwrap().pwm,
            [1000; 16]
        );
    }

    #[test]
    fn omega_of_a_packet_clamps_pwm_outside_1000_to_2000() {
        let mut pwm = [1000u16; 16];
        pwm[..4].copy_from_slice(&[0, 900, 2500, 1250]);
        let p = ServoPacket {
            frame_rate: 400,
            frame_count: 0,
            pwm,
        };
        assert_eq!(p.omega(200.0), [0.0, 0.0, 200.0, 50.0]);
    }

    #[test]
    fn physics_decodes_the_bridge_packets_and_refuses_other_lengths_and_magics() {
        let mut bridge = ApJsonBridge::new(400);
        let mut physics = ApJsonPhysics::new();
        let b = bridge.encode_servos(&actuation([150.0, 0.0, 0.0, 0.0], true));
        let p = physics.feed_servos(&b).unwrap();
        assert_eq!((p.frame_count, p.frame_rate, p.pwm[0]), (0, 400, 1499));
        assert_eq!(p.encode(), b);

        assert_eq!(physics.feed_servos(&b[..39]), None);
        let mut long = b.to_vec();
        long.push(0);
        assert_eq!(physics.feed_servos(&long), None);
        let mut bad_magic = bridge.encode_idle();
        bad_magic[0] ^= 1;
        assert_eq!(physics.feed_servos(&bad_magic), None);
        // The 32-channel variant: magic 29569, 72 bytes.
        let mut p32 = vec![0u8; 72];
        p32[0..2].copy_from_slice(&SERVO_MAGIC_32.to_le_bytes());
        assert_eq!(physics.feed_servos(&p32), None);
        let mut p32_short = bridge.encode_idle();
        p32_short[0..2].copy_from_slice(&SERVO_MAGIC_32.to_le_bytes());
        assert_eq!(physics.feed_servos(&p32_short), None);
        assert_eq!(physics.feed_servos(&[]), None);
        assert_eq!(physics.drops().malformed, 6);
        assert_eq!(physics.drops().total(), 6);
    }

    #[test]
    fn a_repeated_or_older_frame_count_is_stale() {
        let mut bridge = ApJsonBridge::new(400);
        let mut physics = ApJsonPhysics::new();
        let first = bridge.encode_idle();
        let second = bridge.encode_idle();
        assert!(physics.feed_servos(&first).is_some());
        assert!(physics.feed_servos(&first).is_none());
        assert!(physics.feed_servos(&second).is_some());
        assert!(physics.feed_servos(&second).is_none());
        assert!(physics.feed_servos(&first).is_none());
        assert_eq!(physics.drops().stale_time, 3);
        assert_eq!(physics.drops().total(), 3);
    }

    #[test]
    fn model_frame_maps_to_ned_frd_by_flipping_y_and_z() {
        let s: [f64; 12] = std::array::from_fn(|k| k as f64 + 1.0);
        let n = ned_of_model(&s);
        assert_eq!(n.position, [1.0, -2.0, -3.0]);
        assert_eq!(n.velocity, [4.0, -5.0, -6.0]);
        assert_eq!(n.euler, [7.0, -8.0, -9.0]);
        assert_eq!(n.gyro, [10.0, -11.0, -12.0]);
        assert_eq!(model_of_ned(&n), s);
    }

    #[test]
    fn quaternion_of_single_axis_rotations_is_the_half_angle() {
        let a: f64 = 0.7;
        let (s, c) = (a / 2.0).sin_cos();
        let close = |q: [f64; 4], e: [f64; 4]| q.iter().zip(e).all(|(x, y)| (x - y).abs() < 1e-15);
        assert!(close(quaternion_of_euler([a, 0.0, 0.0]), [c, s, 0.0, 0.0]));
        assert!(close(quaternion_of_euler([0.0, a, 0.0]), [c, 0.0, s, 0.0]));
        assert!(close(quaternion_of_euler([0.0, 0.0, a]), [c, 0.0, 0.0, s]));
        // Z-Y-X: yaw first, then pitch: q = q_yaw · q_pitch.
        let q = quaternion_of_euler([0.0, a, a]);
        assert!(close(q, [c * c, -s * s, c * s, s * c]));
    }

    #[test]
    fn euler_of_quaternion_inverts_quaternion_of_euler() {
        for &e in &[
            [0.3, -0.4, 2.9],
            [-3.0, 1.2, -3.1],
            [0.0, -1.5, 0.0],
            [1.0, 0.2, -0.5],
        ] {
            let back = euler_of_quaternion(quaternion_of_euler(e));
            assert!(
                back.iter().zip(e).all(|(b, e)| angle_diff(*b, e) < 1e-12),
                "{e:?} -> {back:?}"
            );
        }
    }

    #[test]
    fn a_model_state_round_trips_with_attitude_positions_exact() {
        let mut physics = ApJsonPhysics::new();
        let mut bridge = ApJsonBridge::new(400);
        let s = [
            0.1 + 0.2,
            -1.0 / 3.0,
            123.456_789_012_345_67,
            1e-7,
            -2.0f64.sqrt(),
            9.87654321e-3,
            0.3,
            -0.45,
            3.0,
            1.0 / 7.0,
            -0.123,
            5.5,
        ];
        let got = feed(&mut bridge, &line(&mut physics, 12.345678, &s));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].time_usec, 12_345_678);
        assert_eq!(got[0].state, s, "every value exact with Euler angles");
    }

    #[test]
    fn a_model_state_round_trips_with_quaternion_attitude_to_1e_9() {
        let mut physics = ApJsonPhysics::new().with_attitude(AttitudeField::Quaternion);
        let mut bridge = ApJsonBridge::new(400);
        let s = sample_state();
        let text = line(&mut physics, 2.0, &s);
        assert!(
            std::str::from_utf8(&text)
                .unwrap()
                .contains("\"quaternion\":[")
        );
        let got = feed(&mut bridge, &text);
        assert_eq!(got.len(), 1);
        for k in (0..6).chain(9..12) {
            assert_eq!(got[0].state[k], s[k], "index {k}");
        }
        for (k, (a, b)) in got[0].state.iter().zip(s).enumerate().skip(6).take(3) {
            assert!(angle_diff(*a, b) < 1e-9, "index {k}");
        }
    }

    #[test]
    fn the_physics_line_is_valid_json_wrapped_in_newlines() {
        let mut physics = ApJsonPhysics::new();
        let text = line(&mut physics, 0.5, &sample_state());
        assert_eq!(text.first(), Some(&b'\n'));
        assert_eq!(text.last(), Some(&b'\n'));
        let v: serde_json::Value = serde_json::from_slice(&text).unwrap();
        assert_eq!(v["timestamp"], 0.5);
        assert_eq!(v["position"][1], 2.5);
        assert_eq!(v["imu"]["gyro"][2], -0.3);
        assert_eq!(v["imu"]["accel_body"][2], -9.81);
        assert_eq!(v["attitude"][2], -2.5);
        assert!(v.get("quaternion").is_none());
    }

    #[test]
    fn tiny_and_huge_numbers_print_in_exponent_form_and_read_back() {
        let mut out = Vec::new();
        for v in [
            1e-300,
            -4.9e-324,
            1.7976931348623157e308,
            1e16,
            123.0,
            -0.0,
            1e-5,
        ] {
            out.clear();
            write_number(&mut out, v);
            let text = std::str::from_utf8(&out).unwrap();
            assert!(text.len() < 25, "{text}");
            let mut r = Reader { s: &out, i: 0 };
            assert_eq!(r.number().unwrap().to_bits(), v.to_bits(), "{text}");
            assert!(serde_json::from_str::<f64>(text).is_ok(), "{text}");
        }
    }

    #[test]
    fn the_readme_example_frame_parses() {
        let mut bridge = ApJsonBridge::new(400);
        let got = feed(
            &mut bridge,
            b"\n{\"timestamp\":2500,\"imu\":{\"gyro\":[0,0,0],\"accel_body\":[0,0,0]},\
              \"position\":[0,0,0],\"attitude\":[0,0,0],\"velocity\":[0,0,0]}\n",
        );
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].time_usec, 2_500_000_000);
        assert!(got[0].state.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn leading_and_trailing_newlines_spaces_and_crlf_are_not_records() {
        let mut bridge = ApJsonBridge::new(400);
        let text = format!("\n\n  {GOOD}  \r\n\r\n\n");
        assert_eq!(feed(&mut bridge, text.as_bytes()).len(), 1);
        assert_eq!(feed(&mut bridge, b"\n\r\n \t\n").len(), 0);
        assert_eq!(bridge.drops().total(), 0);
        // And without any newline at all, as a bare datagram.
        let g2 = GOOD.replace("1.5", "1.6");
        assert_eq!(feed(&mut bridge, g2.as_bytes()).len(), 1);
        assert_eq!(bridge.drops().total(), 0);
        assert_eq!(bridge.states_ok(), 2);
    }

    #[test]
    fn two_objects_in_one_chunk_give_two_states() {
        let mut physics = ApJsonPhysics::new();
        let mut bridge = ApJsonBridge::new(400);
        let mut chunk = line(&mut physics, 1.0, &sample_state());
        chunk.extend(line(&mut physics, 2.0, &sample_state()));
        // And back to back without newlines.
        chunk.extend_from_slice(GOOD.replace("1.5", "3").as_bytes());
        chunk.extend_from_slice(GOOD.replace("1.5", "4").as_bytes());
        let got = feed(&mut bridge, &chunk);
        let times: Vec<u64> = got.iter().map(|o| o.time_usec).collect();
        assert_eq!(times, [1_000_000, 2_000_000, 3_000_000, 4_000_000]);
        assert_eq!(bridge.drops().total(), 0);
    }

    #[test]
    fn an_object_split_across_chunks_parses_once_complete_at_every_split_point() {
        let mut physics = ApJsonPhysics::new();
        for split in 0..=GOOD.len() + 2 {
            let mut bridge = ApJsonBridge::new(400);
            let text = format!("\n{GOOD}\n");
            let (a, b) = text.as_bytes().split_at(split);
            let first = feed(&mut bridge, a);
            let second = feed(&mut bridge, b);
            assert_eq!(first.len() + second.len(), 1, "split at {split}");
            assert_eq!(bridge.drops().total(), 0, "split at {split}");
        }
        // Byte by byte, two lines.
        let mut bridge = ApJsonBridge::new(400);
        let mut text = line(&mut physics, 1.0, &sample_state());
        text.extend(line(&mut physics, 1.001, &sample_state()));
        let n: usize = text.iter().map(|b| feed(&mut bridge, &[*b]).len()).sum();
        assert_eq!(n, 2);
        assert_eq!(bridge.drops().total(), 0);
    }

    #[test]
    fn unknown_and_optional_fields_are_ignored() {
        let mut bridge = ApJsonBridge::new(400);
        let text = r#"{"rng_1":2.5,"windvane":{"direction":0,"speed":1.5},"airspeed":3,
            "velocity_wind":[1,2,3],"rc":{"rc_1":1500},"battery":{"voltage":12.6,"current":3},
            "motor":{"rpm":[1000,1000,1000,1000]},"no_time_sync":true,"odd":[{"a":[[],{}]},null,
            false,"s}{\"\\u00e9"],"timestamp":1,"imu":{"temperature":30,"gyro":[0,0,0],
            "accel_body":[0,0,-9.81],"extra":{"gyro":"not ours"}},"position":[0,0,0],
            "velocity":[0,0,0],"attitude":[0,0,0],"airspeed_nan":NaN,"big":1e999}"#
            .replace('\n', "");
        let got = feed(&mut bridge, text.as_bytes());
        assert_eq!(got.len(), 1, "{:?}", bridge.drops());
    }

    #[test]
    fn a_quaternion_wins_over_euler_angles_and_is_normalised() {
        let mut bridge = ApJsonBridge::new(400);
        let q = quaternion_of_euler([0.2, -0.1, 1.0]).map(|c| 3.0 * c);
        let text = with(
            "quaternion",
            &format!("[{},{},{},{}]", q[0], q[1], q[2], q[3]),
        );
        let got = feed(&mut bridge, text.as_bytes());
        assert_eq!(got.len(), 1);
        let e = [got[0].state[6], -got[0].state[7], -got[0].state[8]];
        for (a, b) in e.iter().zip([0.2, -0.1, 1.0]) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn a_zero_or_non_finite_quaternion_is_a_bad_value() {
        for q in [
            "[0,0,0,0]",
            "[1e-9,0,0,0]",
            "[1,null,0,0]",
            "[1e200,1e200,0,0]",
            "null",
        ] {
            let mut bridge = ApJsonBridge::new(400);
            assert!(
                feed(&mut bridge, with("quaternion", q).as_bytes()).is_empty(),
                "{q}"
            );
            assert_eq!(bridge.drops().bad_value, 1, "{q}");
        }
    }

    #[test]
    fn garbage_and_truncated_json_are_malformed_and_never_panic() {
        let cases: &[&[u8]] = &[
            b"hello\n",
            b"\x00\xff\xfe\n",
            b"[1,2,3]\n",
            b"null\n",
            b"{}",
            b"{\"timestamp\":1,\n",
            b"{\"timestamp\":\n",
            b"{\"timestamp\" 1}",
            b"{\"timestamp\":1,}",
            b"{\"timestamp\":01}",
            b"{\"timestamp\":1.}",
            b"{\"timestamp\":.5}",
            b"{\"timestamp\":-}",
            b"{\"timestamp\":1e}",
            b"{\"timestamp\":+1}",
            b"{\"a\":\"\xff\"}",
            b"{\"a\":\"\\x\"}",
            b"{\"a\":\"\\u12g4\"}",
            b"{\"a\":tru}",
            b"{\"a\" :[1,2}",
            b"{'timestamp':1}",
            b"x}\n",
        ];
        for &c in cases {
            let mut bridge = ApJsonBridge::new(400);
            assert!(feed(&mut bridge, c).is_empty());
            assert_eq!(
                bridge.drops().malformed,
                1,
                "{:?}",
                String::from_utf8_lossy(c)
            );
            assert_eq!(
                bridge.drops().total(),
                1,
                "{:?}",
                String::from_utf8_lossy(c)
            );
        }
        // Truncated at every length, each then ended by a newline.
        for cut in 1..GOOD.len() {
            let mut bridge = ApJsonBridge::new(400);
            let mut t = GOOD.as_bytes()[..cut].to_vec();
            t.push(b'\n');
            assert!(feed(&mut bridge, &t).is_empty(), "cut {cut}");
            assert_eq!(bridge.drops().malformed, 1, "cut {cut}");
        }
    }

    #[test]
    fn text_before_an_object_is_dropped_as_its_own_record() {
        let mut bridge = ApJsonBridge::new(400);
        // The tail of a torn datagram, then a whole one.
        assert!(feed(&mut bridge, b"0.25],\"velocity\":[0,0,0]}").is_empty());
        assert_eq!(feed(&mut bridge, GOOD.as_bytes()).len(), 1);
        assert_eq!(bridge.drops().malformed, 1);
        // After an overlong run of noise as well.
        let noise = "z".repeat(2 * MAX_RECORD);
        let text = format!("{noise}{}", GOOD.replace("1.5", "2"));
        assert_eq!(feed(&mut bridge, text.as_bytes()).len(), 1);
        assert_eq!(bridge.drops().too_long, 1);
        assert_eq!(bridge.drops().total(), 2);
    }

    #[test]
    fn deep_nesting_is_malformed_not_a_stack_overflow() {
        let mut bridge = ApJsonBridge::new(400);
        let deep = format!("{{\"x\":{}1{}}}\n", "[".repeat(2000), "]".repeat(2000));
        assert!(feed(&mut bridge, deep.as_bytes()).is_empty());
        assert_eq!(bridge.drops().malformed, 1);
        let deep = format!("{{\"x\":{}1{}}}\n", "{\"a\":".repeat(500), "}".repeat(500));
        assert!(feed(&mut bridge, deep.as_bytes()).is_empty());
        assert_eq!(bridge.drops().malformed, 2);
    }

    #[test]
    fn missing_required_fields_are_malformed() {
        let v: serde_json::Value = serde_json::from_str(GOOD).unwrap();
        for field in ["timestamp", "imu", "position", "velocity", "attitude"] {
            let mut m = v.as_object().unwrap().clone();
            m.remove(field);
            let mut bridge = ApJsonBridge::new(400);
            assert!(feed(&mut bridge, serde_json::to_string(&m).unwrap().as_bytes()).is_empty());
            assert_eq!(bridge.drops().malformed, 1, "without {field}");
        }
        for imu in [r#"{"gyro":[0,0,0]}"#, r#"{"accel_body":[0,0,0]}"#, "{}"] {
            let mut bridge = ApJsonBridge::new(400);
            assert!(feed(&mut bridge, with("imu", imu).as_bytes()).is_empty());
            assert_eq!(bridge.drops().malformed, 1, "imu {imu}");
        }
    }

    #[test]
    fn wrong_types_lengths_and_duplicates_are_malformed() {
        let cases = [
            with("position", "[1,2]"),
            with("position", "[1,2,3,4]"),
            with("position", "[1,\"2\",3]"),
            with("position", "{\"n\":1}"),
            with("timestamp", "\"1.5\""),
            with("timestamp", "true"),
            with("attitude", "[[0],0,0]"),
            with("imu", "[1,2,3]"),
            with("quaternion", "[1,0,0]"),
            format!("{{\"position\":[0,0,0],{}", &GOOD[1..]),
            format!("{{\"imu\":{{}},{}", &GOOD[1..]),
            GOOD.replace(
                "\"gyro\":[0.1,0.2,0.3]",
                "\"gyro\":[0.1,0.2,0.3],\"gyro\":[1,1,1]",
            ),
        ];
        for c in &cases {
            let mut bridge = ApJsonBridge::new(400);
            assert!(feed(&mut bridge, c.as_bytes()).is_empty(), "{c}");
            assert_eq!(bridge.drops().malformed, 1, "{c}");
        }
    }

    #[test]
    fn nulls_nan_infinity_and_huge_or_implausible_numbers_are_bad_values() {
        let cases = [
            with("timestamp", "null"),
            with("timestamp", "NaN"),
            with("timestamp", "-1"),
            with("timestamp", "1e10"),
            with("position", "[Infinity,0,0]"),
            with("position", "[0,-Infinity,0]"),
            with("position", "[0,0,1e400]"),
            with("position", "[0,0,1e300]"),
            with("position", "[20000,0,0]"),
            with("position", "null"),
            with("velocity", "[null,0,0]"),
            with("velocity", "[0,1e4,0]"),
            with("attitude", "[0,0,1e5]"),
            with("attitude", "[0,NaN,0]"),
            with("imu", r#"{"gyro":[0,0,2e3],"accel_body":[0,0,0]}"#),
            with("imu", r#"{"gyro":[0,0,0],"accel_body":[0,0,-1e300]}"#),
            with("imu", "null"),
            with("imu", r#"{"gyro":null,"accel_body":[0,0,0]}"#),
        ];
        for c in &cases {
            let mut bridge = ApJsonBridge::new(400);
            assert!(feed(&mut bridge, c.as_bytes()).is_empty(), "{c}");
            assert_eq!(bridge.drops().bad_value, 1, "{c}");
            assert_eq!(bridge.drops().total(), 1, "{c}");
        }
    }

    #[test]
    fn a_non_finite_state_is_written_as_null_and_refused() {
        let mut physics = ApJsonPhysics::new();
        let mut bridge = ApJsonBridge::new(400);
        let mut s = sample_state();
        s[4] = f64::NAN;
        let text = line(&mut physics, 1.0, &s);
        assert!(serde_json::from_slice::<serde_json::Value>(&text).is_ok());
        assert!(feed(&mut bridge, &text).is_empty());
        assert_eq!(bridge.drops().bad_value, 1);
    }

    #[test]
    fn timestamps_that_do_not_increase_are_stale() {
        let mut physics = ApJsonPhysics::new();
        let mut bridge = ApJsonBridge::new(400);
        let s = sample_state();
        let times = [1.0, 2.0, 2.0, 1.5, 2.0000004, 2.000001, 0.0];
        let got: Vec<u64> = times
            .iter()
            .flat_map(|&t| feed(&mut bridge, &line(&mut physics, t, &s)))
            .map(|o| o.time_usec)
            .collect();
        // 2.0000004 s rounds to the same µs as 2 s: not an advance of the time stamp.
        assert_eq!(got, [1_000_000, 2_000_000, 2_000_001]);
        assert_eq!(bridge.drops().stale_time, 4);
        assert_eq!(bridge.drops().total(), 4);
        // A refused state does not move the clock.
        let mut bridge = ApJsonBridge::new(400);
        feed(
            &mut bridge,
            with("position", "[1e9,0,0]").replace("1.5", "9").as_bytes(),
        );
        assert_eq!(feed(&mut bridge, GOOD.as_bytes()).len(), 1);
    }

    #[test]
    fn an_overlong_record_is_too_long_and_the_next_one_still_parses() {
        let mut bridge = ApJsonBridge::new(400);
        let pad = "x".repeat(MAX_RECORD);
        let long = format!("{{\"pad\":\"{pad}\",{}", &GOOD[1..]);
        assert!(feed(&mut bridge, long.as_bytes()).is_empty());
        assert_eq!(bridge.drops().too_long, 1);
        assert_eq!(bridge.drops().total(), 1);
        assert_eq!(bridge.drops().bytes_skipped, long.len() as u64);
        // The overlong object ended at its closing brace, so the next one is read whole.
        assert_eq!(feed(&mut bridge, GOOD.as_bytes()).len(), 1);
        // An overlong line without braces ends at its newline.
        assert!(feed(&mut bridge, pad.repeat(3).as_bytes()).is_empty());
        assert_eq!(bridge.drops().too_long, 2);
        assert_eq!(
            feed(
                &mut bridge,
                format!("\n{}", GOOD.replace("1.5", "2")).as_bytes()
            )
            .len(),
            1
        );
        // Exactly MAX_RECORD bytes is still accepted.
        let good = GOOD.replace("1.5", "3");
        let fill = MAX_RECORD - good.len() - "\"p\":\"\",".len();
        let exact = format!("{{\"p\":\"{}\",{}", "y".repeat(fill), &good[1..]);
        assert_eq!(exact.len(), MAX_RECORD);
        assert_eq!(feed(&mut bridge, exact.as_bytes()).len(), 1);
        assert_eq!(bridge.drops().total(), 2);
    }

    #[test]
    fn braces_inside_strings_do_not_end_a_record() {
        let mut bridge = ApJsonBridge::new(400);
        let text = format!("{{\"note\":\"}}{{\\\"}}\",{}", &GOOD[1..]);
        let (a, b) = text.as_bytes().split_at(12);
        assert!(feed(&mut bridge, a).is_empty());
        assert_eq!(feed(&mut bridge, b).len(), 1);
        assert_eq!(bridge.drops().total(), 0);
    }

    // --- Fuzzing. `PROPTEST_CASES` sets the cases of every test below (default 2000).

    fn cases() -> u32 {
        std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(2000)
    }

    /// What every state the bridge gives must satisfy, whatever it was fed.
    fn check_outputs(bridge: &ApJsonBridge, got: &[Observation]) {
        assert!(got.iter().all(|o| plausible(&o.state)));
        assert!(got.windows(2).all(|w| w[0].time_usec < w[1].time_usec));
        assert_eq!(bridge.states_ok(), got.len() as u64);
        assert!(bridge.record.len() <= MAX_RECORD);
        assert!(
            bridge.record.capacity() <= MAX_RECORD,
            "the record buffer never grows"
        );
    }

    fn model_state() -> impl Strategy<Value = [f64; 12]> {
        (
            prop::array::uniform6(-1e4..1e4f64),
            prop::array::uniform3(-1.0..1.0f64),
            prop::array::uniform3(-1e3..1e3f64),
            (-3.1..3.1f64, -1.5..1.5f64, -3.1..3.1f64),
        )
            .prop_map(|(pv, scale, rates, (phi, theta, psi))| {
                let mut s = [0.0; 12];
                s[..3].copy_from_slice(&pv[..3]);
                // Velocities within MAX_ABS_VELOCITY.
                for ((v, p), c) in s[3..6].iter_mut().zip(&pv[3..]).zip(scale) {
                    *v = p * 0.1 * c;
                }
                s[6..9].copy_from_slice(&[phi, theta, psi]);
                s[9..].copy_from_slice(&rates);
                s
            })
    }

    /// A valid line, then mutated: byte flips, cuts, insertions, duplicated spans.
    fn corrupted_line() -> impl Strategy<Value = Vec<u8>> {
        (
            model_state(),
            any::<bool>(),
            prop::collection::vec((any::<u8>(), any::<prop::sample::Index>(), 0..4u8), 1..6),
        )
            .prop_map(|(s, quaternion, edits)| {
                let field = if quaternion {
                    AttitudeField::Quaternion
                } else {
                    AttitudeField::Euler
                };
                let mut physics = ApJsonPhysics::new().with_attitude(field);
                let mut v = line(&mut physics, 1.0, &s);
                for (byte, at, kind) in edits {
                    let i = at.index(v.len().max(1));
                    match kind {
                        0 if i < v.len() => v[i] = byte,
                        1 => v.truncate(i),
                        2 => v.insert(i.min(v.len()), byte),
                        _ => {
                            let span = v[i.min(v.len())..].iter().take(byte as usize).copied();
                            let span: Vec<u8> = span.collect();
                            v.extend(span);
                        }
                    }
                }
                v
            })
    }

    /// A corrupted servo packet: flips, cuts, extensions of a valid one.
    fn corrupted_packet() -> impl Strategy<Value = Vec<u8>> {
        (
            prop::array::uniform16(any::<u16>()),
            any::<u32>(),
            prop::collection::vec((any::<u8>(), 0..48usize, 0..3u8), 0..4),
        )
            .prop_map(|(pwm, frame_count, edits)| {
                let mut v = ServoPacket {
                    frame_rate: 400,
                    frame_count,
                    pwm,
                }
                .encode()
                .to_vec();
                for (byte, i, kind) in edits {
                    match kind {
                        0 if i < v.len() => v[i] ^= byte,
                        1 => v.truncate(i),
                        _ => v.push(byte),
                    }
                }
                v
            })
    }

    /// JSON documents built from our fields, unknown ones and wrong values.
    /// The members of a JSON object, as (key, value text).
    fn json_document() -> impl Strategy<Value = Vec<(&'static str, String)>> {
        // Mostly valid numbers, so that whole documents are often valid.
        let number = prop_oneof![
            40 => (-1e3..1e3f64).prop_map(|v| format!("{v}")),
            2 => any::<f64>().prop_map(|v| if v.is_finite() {
                format!("{v:e}")
            } else {
                "0".into()
            }),
            4 => (-5..5i32).prop_map(|v| v.to_string()),
            1 => Just("null".to_string()),
            1 => Just("1e999".to_string()),
        ];
        let leaf = prop_oneof![
            number.clone(),
            Just("true".to_string()),
            Just("\"s{}\\\"[\"".to_string()),
        ];
        let value = leaf.prop_recursive(4, 24, 4, |inner| {
            prop_oneof![
                prop::collection::vec(inner.clone(), 0..4)
                    .prop_map(|v| format!("[{}]", v.join(","))),
                prop::collection::vec((prop::sample::select(KEYS), inner), 0..4).prop_map(|m| {
                    let kv: Vec<String> = m.iter().map(|(k, v)| format!("\"{k}\":{v}")).collect();
                    format!("{{{}}}", kv.join(","))
                }),
            ]
        });
        let vec_n = |n: usize| {
            prop::collection::vec(number.clone(), n..=n).prop_map(|v| format!("[{}]", v.join(",")))
        };
        let some = |p: f64, s: BoxedStrategy<String>| prop::option::weighted(p, s);
        let required = (
            some(
                0.95,
                prop_oneof![4 => (0.0..1e3f64).prop_map(|v| format!("{v}")), 1 => number.clone()]
                    .boxed(),
            ),
            some(
                0.95,
                (vec_n(3), vec_n(3))
                    .prop_map(|(g, a)| format!("{{\"gyro\":{g},\"accel_body\":{a}}}"))
                    .boxed(),
            ),
            some(0.95, vec_n(3).boxed()),
            some(0.95, vec_n(3).boxed()),
            some(0.7, vec_n(3).boxed()),
            some(0.4, vec_n(4).boxed()),
        );
        // Mostly unknown keys; ours now and then, as duplicates.
        let key = prop_oneof![
            1 => prop::sample::select(KEYS),
            3 => prop::sample::select(&KEYS[6..]),
        ];
        let extra = prop::collection::vec((key, value), 0..3);
        (required, extra).prop_flat_map(|((t, imu, p, v, e, q), extra)| {
            let named = [
                ("timestamp", t),
                ("imu", imu),
                ("position", p),
                ("velocity", v),
                ("attitude", e),
                ("quaternion", q),
            ];
            let mut kv: Vec<(&str, String)> = named
                .into_iter()
                .filter_map(|(k, v)| Some((k, v?)))
                .collect();
            kv.extend(extra);
            // Field order does not matter to either reader.
            Just(kv).prop_shuffle()
        })
    }

    fn object_text<'a>(members: impl IntoIterator<Item = &'a (&'a str, String)>) -> String {
        let kv: Vec<String> = members
            .into_iter()
            .map(|(k, v)| format!("\"{k}\":{v}"))
            .collect();
        format!("{{{}}}", kv.join(","))
    }

    /// Our top-level keys first, then ones the reader must skip (`gyro` is ours only in `imu`).
    const KEYS: &[&str] = &[
        "timestamp",
        "imu",
        "position",
        "velocity",
        "attitude",
        "quaternion",
        "gyro",
        "accel_body",
        "rng_1",
        "airspeed",
        "windvane",
        "x",
    ];

    /// serde_json's reading of a state record, as a reference for the hand-written reader.
    #[derive(serde::Deserialize)]
    struct RefState {
        timestamp: f64,
        imu: RefImu,
        position: [f64; 3],
        velocity: [f64; 3],
        attitude: Option<[f64; 3]>,
        quaternion: Option<[f64; 4]>,
    }

    #[derive(serde::Deserialize)]
    struct RefImu {
        gyro: [f64; 3],
        accel_body: [f64; 3],
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

        #[test]
        fn fuzz_random_bytes_in_random_chunks_never_panic_the_bridge(
            bytes in prop::collection::vec(any::<u8>(), 0..600),
            cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..5),
        ) {
            let mut bridge = ApJsonBridge::new(400);
            let mut got = Vec::new();
            let mut cuts: Vec<usize> = cuts.iter().map(|c| c.index(bytes.len() + 1)).collect();
            cuts.sort_unstable();
            let mut from = 0;
            for to in cuts.into_iter().chain([bytes.len()]) {
                bridge.feed(&bytes[from..to], &mut |o| got.push(o));
                from = to;
            }
            check_outputs(&bridge, &got);
        }

        #[test]
        fn fuzz_corrupted_lines_never_panic_and_never_pass_a_bad_state(
            lines in prop::collection::vec(corrupted_line(), 1..4),
        ) {
            let mut bridge = ApJsonBridge::new(400);
            let mut got = Vec::new();
            for l in &lines {
                bridge.feed(l, &mut |o| got.push(o));
            }
            check_outputs(&bridge, &got);
        }

        #[test]
        fn fuzz_the_reader_agrees_with_serde_json(members in json_document()) {
            let doc = object_text(&members);
            let mut bridge = ApJsonBridge::new(400);
            let got = feed(&mut bridge, format!("{doc}\n").as_bytes());
            check_outputs(&bridge, &got);
            let read = |doc: &str| {
                serde_json::from_str::<RefState>(doc)
                    .ok()
                    .filter(|r| r.attitude.is_some() || r.quaternion.is_some())
            };
            let reference = read(&doc);
            let (mine_ok, serde_ok) = (!got.is_empty(), reference.is_some());
            if serde_ok {
                // serde_json reads it: ours may only refuse its values, not its text.
                prop_assert_eq!(bridge.drops().malformed, 0, "{}", doc);
            }
            if mine_ok {
                // Ours passed it: serde_json must read it too, to the same values.
                // Both readers use the quaternion when there is one; serde_json still refuses an
                // unused attitude it cannot read (null, 1e999), ours ignores it, as ArduPilot.
                let has_quaternion = members.iter().any(|(k, _)| *k == "quaternion");
                let used = object_text(
                    members.iter().filter(|(k, _)| !(has_quaternion && *k == "attitude")),
                );
                let r = read(&used).expect("serde_json refused what the reader passed");
                let o = got[0].state;
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(1.0);
                prop_assert!(close(o[0], r.position[0]) && close(o[1], -r.position[1]));
                prop_assert!(close(o[5], -r.velocity[2]) && close(o[11], -r.imu.gyro[2]));
                prop_assert!(r.imu.accel_body.iter().all(|a| a.is_finite()));
                prop_assert_eq!(got[0].time_usec, (r.timestamp * 1e6).round() as u64);
            }
        }

        #[test]
        fn fuzz_states_round_trip_exactly_or_to_1e_9_in_angle(
            s in model_state(),
            t in 0.0..1e6f64,
            quaternion in any::<bool>(),
        ) {
            let field = if quaternion { AttitudeField::Quaternion } else { AttitudeField::Euler };
            let mut physics = ApJsonPhysics::new().with_attitude(field);
            let mut bridge = ApJsonBridge::new(400);
            let got = feed(&mut bridge, &line(&mut physics, t, &s));
            prop_assert_eq!(got.len(), 1);
            prop_assert_eq!(got[0].time_usec, (t * 1e6).round() as u64);
            for k in (0..6).chain(9..12) {
                prop_assert_eq!(got[0].state[k].to_bits(), s[k].to_bits());
            }
            for (a, b) in got[0].state.iter().zip(s).skip(6).take(3) {
                if quaternion {
                    prop_assert!(angle_diff(*a, b) < 1e-9);
                } else {
                    prop_assert_eq!(a.to_bits(), b.to_bits());
                }
            }
        }

        #[test]
        fn fuzz_random_and_corrupted_servo_packets_never_panic_the_physics(
            random in prop::collection::vec(any::<u8>(), 0..80),
            corrupted in prop::collection::vec(corrupted_packet(), 1..4),
        ) {
            let mut physics = ApJsonPhysics::new();
            let mut fed = 0u64;
            let mut ok = 0u64;
            for p in std::iter::once(&random).chain(&corrupted) {
                fed += 1;
                if let Some(pkt) = physics.feed_servos(p) {
                    ok += 1;
                    prop_assert_eq!(p.len(), SERVO_PACKET_LEN);
                    prop_assert_eq!(&pkt.encode()[..], &p[..]);
                    let w = pkt.omega(OMEGA_MAX);
                    prop_assert!(w.iter().all(|w| (0.0..=OMEGA_MAX).contains(w)));
                }
            }
            prop_assert_eq!(ok + physics.drops().total(), fed);
        }
    }
}
