//! Betaflight SITL's simulator packets, as `src/platform/SIMULATOR/sitl.c` and
//! `src/platform/SIMULATOR/target/SITL/target.h` of Betaflight 4.6.0 define them, and every
//! frame conversion between them and the model.
//!
//! Three UDP flows, each a C struct copied to the wire as it lies in memory (host byte order:
//! little-endian on every machine the SITL builds for):
//!
//! * **state** (`fdm_packet`, 144 bytes, 18 f64), into Betaflight's port 9003: time stamp (s),
//!   gyro (rad/s), accelerometer (m/s²), attitude quaternion `w, x, y, z`, velocity, position,
//!   pressure (Pa). A datagram of any other size is ignored by Betaflight.
//! * **RC** (`rc_packet`, 40 bytes: f64 time stamp and 16 u16 channels in µs), into its port
//!   9004. Channel order is its default `map AETR1234`: roll, pitch, throttle, yaw, AUX1, ...
//! * **motors** (`servo_packet`, 16 bytes, 4 f32 in 0..1), from Betaflight to the simulator's
//!   port 9002: `motor_speed[3] = M1, [0] = M2, [1] = M3, [2] = M4`, each
//!   `(output − 1000 µs) / 1000`, written through an `int16_t` and so in whole thousandths.
//!
//! What Betaflight does with a state (`updateState`): gyro `(x, y, z) = 16.4·(p, −q, −r)` in
//! deg/s, so its gyro frame is forward-left-up; accelerometer `(x, y, z) = −256/g·(a0, a1, a2)`,
//! so the packet carries minus the specific force in that same forward-left-up frame (at rest
//! level: `(0, 0, −g)`, which Betaflight reads as +1 g up); the quaternion (body FRD → NED,
//! `imuSetAttitudeQuat`, used as the attitude directly: USE_IMU_CALC is off); the pressure cast
//! to whole pascals (`virtualBaroSet(int32_t)`: 1 Pa is about 8 cm). Velocity and position feed
//! only its virtual GPS, which this build does not have (no USE_GPS): we send NED metres and m/s
//! for the record.
//!
//! Frames: the model's body is x toward rotor 1, y toward rotor 4, z up, which is
//! forward-left-up, Betaflight's own gyro frame; world z up. See [`hil_bridge::frames`] for NED/FRD.

use hil_bridge::frames::quat_from_euler;
use hil_plant::state;

/// Betaflight's ports (sitl.c `PORT_STATE`, `PORT_RC`, `PORT_PWM`).
pub const STATE_PORT: u16 = 9003;
pub const RC_PORT: u16 = 9004;
pub const MOTOR_PORT: u16 = 9002;
/// UART1 of the SITL is TCP 5760 + 1: its CLI and MSP.
pub const MSP_PORT: u16 = 5761;

pub const STATE_LEN: usize = 18 * 8;
pub const RC_LEN: usize = 8 + 16 * 2;
pub const MOTOR_LEN: usize = 4 * 4;
/// RC channels in a packet (target.h `SIMULATOR_MAX_RC_CHANNELS`).
pub const RC_CHANNELS: usize = 16;

/// Standard sea-level pressure (Pa), and the constants of Betaflight's own
/// `pressureToAltitude`, `(1 − (p/p0)^0.190295)·44330 m`, whose inverse we send.
pub const SEA_LEVEL_PA: f64 = 101_325.0;
const BARO_EXPONENT: f64 = 0.190295;
const BARO_SCALE_M: f64 = 44_330.0;

/// The pressure (Pa) at `altitude_m` above mean sea level, by the inverse of Betaflight's
/// altitude formula, so that its barometer reads our height back.
pub fn pressure_at(altitude_m: f64) -> f64 {
    SEA_LEVEL_PA
        * (1.0 - altitude_m / BARO_SCALE_M)
            .max(0.0)
            .powf(1.0 / BARO_EXPONENT)
}

/// Betaflight's altitude (m) of a pressure, `barometer.c` `pressureToAltitude`.
pub fn altitude_of(pressure_pa: f64) -> f64 {
    (1.0 - (pressure_pa / SEA_LEVEL_PA).powf(BARO_EXPONENT)) * BARO_SCALE_M
}

/// One state packet (`fdm_packet`) of the model's state.
///
/// * `time_s`: the packet's time stamp. Betaflight scales its clock by the ratio of time-stamp
///   steps under 20 ms to arrival spacings (see [`super::fly::STAMP_STEP_S`] for why ours are
///   25 ms apart).
/// * `s`: the model's state; `specific_force`: the accelerometer's reading in the model's body
///   frame ([`hil_plant::Plant::specific_force`]); `altitude_m`: above mean sea level.
pub fn encode_state(
    time_s: f64,
    s: &[f64; 12],
    specific_force: [f64; 3],
    altitude_m: f64,
    out: &mut [u8; STATE_LEN],
) {
    use state::*;
    // Body FRD rates (p, q, r) = (φ̇, −θ̇, −ψ̇); Betaflight turns them into (p, −q, −r).
    let gyro = [s[DPHI], -s[DTHETA], -s[DPSI]];
    // Betaflight negates each axis into its forward-left-up frame, which is the model's body.
    let acc = specific_force.map(|f| -f);
    // FRD in NED: roll = φ, pitch = −θ, yaw = −ψ.
    let q = quat_from_euler(s[PHI], -s[THETA], -s[PSI]);
    let vel = [s[VX], -s[VY], -s[VZ]];
    let pos = [s[X], -s[Y], -s[Z]];
    let fields: [f64; 18] = [
        time_s,
        gyro[0],
        gyro[1],
        gyro[2],
        acc[0],
        acc[1],
        acc[2],
        q[0],
        q[1],
        q[2],
        q[3],
        vel[0],
        vel[1],
        vel[2],
        pos[0],
        pos[1],
        pos[2],
        pressure_at(altitude_m),
    ];
    for (chunk, v) in out.chunks_exact_mut(8).zip(fields) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
}

/// The sticks and switches of one RC packet, in µs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sticks {
    pub roll: u16,
    pub pitch: u16,
    pub throttle: u16,
    pub yaw: u16,
    pub aux1: u16,
    pub aux2: u16,
}

impl Sticks {
    /// Centred sticks, throttle down, both switches low: what a pilot holds before arming.
    pub const IDLE: Sticks = Sticks {
        roll: 1500,
        pitch: 1500,
        throttle: 1000,
        yaw: 1500,
        aux1: 1000,
        aux2: 1000,
    };
}

/// One RC packet (`rc_packet`): AETR, AUX1, AUX2, and the other ten channels low (1000 µs: no
/// mode is configured on them).
pub fn encode_rc(time_s: f64, s: &Sticks, out: &mut [u8; RC_LEN]) {
    out[..8].copy_from_slice(&time_s.to_le_bytes());
    let mut ch = [1000u16; RC_CHANNELS];
    ch[..6].copy_from_slice(&[s.roll, s.pitch, s.throttle, s.yaw, s.aux1, s.aux2]);
    for (chunk, v) in out[8..].chunks_exact_mut(2).zip(ch) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
}

/// Why a motor datagram was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadMotors {
    /// Not 16 bytes.
    Length,
    /// A value that is not finite or outside 0..1 (3D mode, which we do not configure, would
    /// send −1..1).
    Value,
}

/// The motor packet's four values, in Betaflight's motor order M1..M4 (undoing sitl.c's
/// remap `motor_speed[3] = M1, [0] = M2, [1] = M3, [2] = M4`).
pub fn decode_motors(bytes: &[u8]) -> Result<[f32; 4], BadMotors> {
    if bytes.len() != MOTOR_LEN {
        return Err(BadMotors::Length);
    }
    let f = |i: usize| {
        f32::from_le_bytes([
            bytes[4 * i],
            bytes[4 * i + 1],
            bytes[4 * i + 2],
            bytes[4 * i + 3],
        ])
    };
    let packet = [f(0), f(1), f(2), f(3)];
    if packet.iter().any(|v| !(0.0..=1.0).contains(v)) {
        return Err(BadMotors::Value);
    }
    Ok([packet[3], packet[0], packet[1], packet[2]])
}

/// Which of the model's rotors (0-based) each Betaflight motor M1..M4 drives, with
/// `mixer QUADP`: M1 rear (rotor 3, −x), M2 right (rotor 2, −y), M3 left (rotor 4, +y), M4 front
/// (rotor 1, +x).
pub const ROTOR_OF_MOTOR: [usize; 4] = [2, 1, 3, 0];

/// Rotor speeds (rad/s) of Betaflight's motor values: `Ω = Ω_max · value`, an ESC holding a
/// speed proportional to its command (thrust then grows with the square of the command, as a
/// real propeller's does).
pub fn rotor_speeds(motors: [f32; 4], omega_max: f64) -> [f64; 4] {
    let mut omega = [0.0; 4];
    for (m, v) in motors.iter().enumerate() {
        omega[ROTOR_OF_MOTOR[m]] = f64::from(*v) * omega_max;
    }
    omega
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_bridge::frames::rotate_frd_to_ned;
    use proptest::prelude::*;

    fn fields(p: &[u8; STATE_LEN]) -> [f64; 18] {
        let mut f = [0.0; 18];
        for (i, c) in p.chunks_exact(8).enumerate() {
            f[i] = f64::from_le_bytes(c.try_into().unwrap());
        }
        f
    }

    /// What sitl.c's `updateState` makes of a packet: gyro deg/s and accelerometer in units of
    /// 1 g = 256 (before its int16 cast), in its own frame.
    fn betaflight_reads(p: &[f64; 18]) -> ([f64; 3], [f64; 3]) {
        let gyro = [p[1], -p[2], -p[3]].map(|v| v.to_degrees());
        let acc_scale = 256.0 / 9.80665;
        let acc = [-p[4], -p[5], -p[6]].map(|v| v * acc_scale);
        (gyro, acc)
    }

    #[test]
    fn the_packets_have_the_sizes_of_the_c_structs() {
        assert_eq!((STATE_LEN, RC_LEN, MOTOR_LEN), (144, 40, 16));
    }

    #[test]
    fn at_rest_on_the_ground_betaflight_reads_one_g_up_level_and_the_ground_pressure() {
        let mut out = [0; STATE_LEN];
        encode_state(2.5, &[0.0; 12], [0.0, 0.0, 9.80665], 488.0, &mut out);
        let p = fields(&out);
        assert_eq!(p[0], 2.5);
        let (gyro, acc) = betaflight_reads(&p);
        assert_eq!(gyro, [0.0; 3]);
        assert!((acc[2] - 256.0).abs() < 1e-9 && acc[0] == 0.0 && acc[1] == 0.0);
        assert_eq!(&p[7..11], &[1.0, 0.0, 0.0, 0.0]);
        assert!((altitude_of(p[17]) - 488.0).abs() < 1e-6, "{}", p[17]);
        // Sea level is the standard atmosphere's 101 325 Pa.
        assert_eq!(pressure_at(0.0), SEA_LEVEL_PA);
    }

    #[test]
    fn a_roll_right_reads_as_betaflights_positive_roll_rate_and_angle() {
        // φ > 0 lowers the right side (body y toward rotor 4 is left): Betaflight's roll is
        // positive for right side down, its gyro x too.
        let mut s = [0.0; 12];
        s[state::PHI] = 0.2;
        s[state::DPHI] = 0.5;
        let mut out = [0; STATE_LEN];
        encode_state(0.0, &s, [0.0; 3], 0.0, &mut out);
        let p = fields(&out);
        let (gyro, _) = betaflight_reads(&p);
        assert!(gyro[0] > 0.0 && gyro[1] == 0.0 && gyro[2] == 0.0);
        // The body's right axis (FRD y) points down in NED: it is the side that went down.
        let q = [p[7], p[8], p[9], p[10]];
        let right = rotate_frd_to_ned(q, [0.0, 1.0, 0.0]).unwrap();
        assert!(right[2] > 0.0, "{right:?}");
    }

    #[test]
    fn a_nose_down_pitch_reads_as_betaflights_positive_pitch_rate() {
        // θ > 0 tips the nose down (it drives the body toward +x); Betaflight's pitch rate is
        // positive nose down (its mixer speeds up the rear motors for it).
        let mut s = [0.0; 12];
        s[state::THETA] = 0.1;
        s[state::DTHETA] = 0.3;
        let mut out = [0; STATE_LEN];
        encode_state(0.0, &s, [0.0; 3], 0.0, &mut out);
        let p = fields(&out);
        let (gyro, _) = betaflight_reads(&p);
        assert!(gyro[1] > 0.0 && gyro[0] == 0.0 && gyro[2] == 0.0);
        let nose = rotate_frd_to_ned(q_of(&p), [1.0, 0.0, 0.0]).unwrap();
        assert!(nose[2] > 0.0, "the nose points down: {nose:?}");
    }

    fn q_of(p: &[f64; 18]) -> [f64; 4] {
        [p[7], p[8], p[9], p[10]]
    }

    #[test]
    fn a_turn_to_the_left_reads_as_betaflights_positive_yaw_rate() {
        // ψ̇ > 0 turns the nose left (about z up); Betaflight's gyro z is positive that way
        // (its yaw stick to the right asks for a negative rate).
        let mut s = [0.0; 12];
        s[state::DPSI] = 0.4;
        s[state::PSI] = 0.3;
        let mut out = [0; STATE_LEN];
        encode_state(0.0, &s, [0.0; 3], 0.0, &mut out);
        let p = fields(&out);
        let (gyro, _) = betaflight_reads(&p);
        assert!(gyro[2] > 0.0 && gyro[0] == 0.0 && gyro[1] == 0.0);
        // Nose left of north is toward west: a negative NED heading.
        let nose = rotate_frd_to_ned(q_of(&p), [1.0, 0.0, 0.0]).unwrap();
        assert!(nose[1] < 0.0, "{nose:?}");
    }

    #[test]
    fn positions_and_velocities_go_out_in_ned() {
        let s = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut out = [0; STATE_LEN];
        encode_state(0.0, &s, [0.0; 3], 0.0, &mut out);
        let p = fields(&out);
        assert_eq!(&p[11..14], &[0.1, -0.2, -0.3]);
        assert_eq!(&p[14..17], &[1.0, -2.0, -3.0]);
    }

    #[test]
    fn the_rc_packet_is_aetr_then_the_switches_then_low_channels() {
        let mut out = [0; RC_LEN];
        let s = Sticks {
            roll: 1600,
            pitch: 1400,
            throttle: 1200,
            yaw: 1550,
            aux1: 2000,
            aux2: 1800,
        };
        encode_rc(3.25, &s, &mut out);
        assert_eq!(f64::from_le_bytes(out[..8].try_into().unwrap()), 3.25);
        let ch: Vec<u16> = out[8..]
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        assert_eq!(&ch[..6], &[1600, 1400, 1200, 1550, 2000, 1800]);
        assert!(ch[6..].iter().all(|v| *v == 1000));
    }

    fn motor_packet(v: [f32; 4]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn motors_come_back_in_betaflight_order_and_drive_the_quadp_rotors() {
        // sitl.c: motor_speed[3] = M1, [0] = M2, [1] = M3, [2] = M4.
        let m = decode_motors(&motor_packet([0.2, 0.3, 0.4, 0.1])).unwrap();
        assert_eq!(m, [0.1, 0.2, 0.3, 0.4]);
        // QUADP: M1 rear = rotor 3, M2 right = rotor 2, M3 left = rotor 4, M4 front = rotor 1.
        let w = rotor_speeds([0.1, 0.2, 0.3, 0.4], 100.0);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-5;
        assert!(close(w[0], 40.0) && close(w[1], 20.0) && close(w[2], 10.0) && close(w[3], 30.0));
    }

    #[test]
    fn a_motor_datagram_of_another_size_or_value_is_refused() {
        assert_eq!(decode_motors(&[0; 15]), Err(BadMotors::Length));
        assert_eq!(decode_motors(&[0; 17]), Err(BadMotors::Length));
        assert_eq!(decode_motors(&[]), Err(BadMotors::Length));
        for bad in [f32::NAN, -0.5, 1.5, f32::INFINITY] {
            assert_eq!(
                decode_motors(&motor_packet([0.5, bad, 0.5, 0.5])),
                Err(BadMotors::Value)
            );
        }
        assert!(decode_motors(&motor_packet([0.0, 1.0, 0.5, 0.055])).is_ok());
    }

    proptest! {
        #[test]
        fn the_barometer_reads_our_altitude_back(h in -400.0f64..9000.0) {
            prop_assert!((altitude_of(pressure_at(h)) - h).abs() < 1e-6);
        }

        #[test]
        fn any_motor_datagram_decodes_or_is_refused_without_panicking(
            bytes in proptest::collection::vec(any::<u8>(), 0..40)
        ) {
            if let Ok(m) = decode_motors(&bytes) {
                prop_assert!(m.iter().all(|v| (0.0..=1.0).contains(v)));
            }
        }
    }
}
