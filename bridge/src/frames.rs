//! Frame conversions between the model's conventions and MAVLink's.
//!
//! The model's state is `[x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]` with world z
//! up, Z-Y-X Euler angles `R = Rz(psi)·Ry(theta)·Rx(phi)` (body to world), body x toward rotor 1
//! and y toward rotor 4, and the Euler-angle rates taken as the body rates. MAVLink speaks NED
//! (world) and FRD (body). The two are a 180° rotation about x apart, `S = diag(1, −1, −1)`:
//!
//! ```text
//! n = x    e = −y    d = −z              (vn, ve, vd) = (vx, −vy, −vz)
//! roll = phi   pitch = −theta   yaw = −psi    R_ned = S·R·S = Rz(−psi)·Ry(−theta)·Rx(phi)
//! (p, q, r) = (dphi, −dtheta, −dpsi)
//! ```
//!
//! Positions on the wire are geodetic (HIL_STATE_QUATERNION): a flat earth around an [`Origin`]
//! maps them to local NED metres. Quaternions are `[w, x, y, z]`, rotating body FRD to NED.
//! Everything here is a pure function; nothing panics on any input.

use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

/// Equatorial earth radius of the flat-earth projection (WGS-84 a), metres.
pub const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// Metres of northing per 1e-7 degree of latitude (≈ 1.11 cm).
pub const LAT_QUANTUM_M: f64 = EARTH_RADIUS_M * 1e-7 * PI / 180.0;

/// Metres of altitude per wire unit (the wire carries millimetres).
pub const ALT_QUANTUM_M: f64 = 1e-3;

/// The geodetic point that local NED `(0, 0, 0)` is pinned to.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Origin {
    /// Latitude, degrees north.
    pub lat_deg: f64,
    /// Longitude, degrees east.
    pub lon_deg: f64,
    /// Altitude above mean sea level, metres.
    pub alt_m: f64,
}

impl Default for Origin {
    /// PX4's default SITL home (Zürich Irchel park), so logs line up with PX4 tooling.
    fn default() -> Self {
        Self {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        }
    }
}

/// Why a `"LAT,LON,ALT"` string is not an [`Origin`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OriginError {
    #[error("origin must be \"LAT,LON,ALT\" (three comma-separated numbers), got {0:?}")]
    Shape(String),
    #[error("origin {part}: {value:?} is not a number")]
    NotANumber { part: &'static str, value: String },
    #[error("origin {part}: {value} is out of range (must be {allowed})")]
    OutOfRange {
        part: &'static str,
        value: f64,
        allowed: &'static str,
    },
}

impl FromStr for Origin {
    type Err = OriginError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let [lat, lon, alt] = parts[..] else {
            return Err(OriginError::Shape(s.to_owned()));
        };
        let num = |part: &'static str, text: &str, limit: f64, allowed: &'static str| {
            let value: f64 = text.parse().map_err(|_| OriginError::NotANumber {
                part,
                value: text.to_owned(),
            })?;
            if !(value.is_finite() && value.abs() <= limit) {
                return Err(OriginError::OutOfRange {
                    part,
                    value,
                    allowed,
                });
            }
            Ok(value)
        };
        Ok(Self {
            lat_deg: num("latitude", lat, 90.0, "finite, within ±90°")?,
            lon_deg: num("longitude", lon, 180.0, "finite, within ±180°")?,
            alt_m: num("altitude", alt, f64::MAX, "finite")?,
        })
    }
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{},{},{}", self.lat_deg, self.lon_deg, self.alt_m)
    }
}

/// Rounds to the nearest integer; saturates at the i32 range and maps NaN to 0 (what `as` does),
/// so that no input panics.
fn round_i32(x: f64) -> i32 {
    x.round() as i32
}

impl Origin {
    /// Local NED metres to wire units `(lat 1e-7 deg, lon 1e-7 deg, alt mm)`, flat earth:
    /// `lat = lat0 + n/R`, `lon = lon0 + e/(R·cos lat0)`, `alt = alt0 − d`, each rounded to the
    /// nearest unit (saturating at the i32 range).
    pub fn to_geodetic(&self, n: f64, e: f64, d: f64) -> (i32, i32, i32) {
        let lat = self.lat_deg + (n / EARTH_RADIUS_M).to_degrees();
        let lon =
            self.lon_deg + (e / (EARTH_RADIUS_M * self.lat_deg.to_radians().cos())).to_degrees();
        let alt = self.alt_m - d;
        (
            round_i32(lat * 1e7),
            round_i32(lon * 1e7),
            round_i32(alt * 1e3),
        )
    }

    /// Wire units `(lat 1e-7 deg, lon 1e-7 deg, alt mm)` to local NED metres: the inverse of
    /// [`Origin::to_geodetic`] up to its rounding.
    pub fn to_local(&self, lat_e7: i32, lon_e7: i32, alt_mm: i32) -> (f64, f64, f64) {
        let dlat = (f64::from(lat_e7) * 1e-7 - self.lat_deg).to_radians();
        let dlon = (f64::from(lon_e7) * 1e-7 - self.lon_deg).to_radians();
        let n = dlat * EARTH_RADIUS_M;
        let e = dlon * EARTH_RADIUS_M * self.lat_deg.to_radians().cos();
        let d = self.alt_m - f64::from(alt_mm) * 1e-3;
        (n, e, d)
    }

    /// Size of one wire unit in local metres `(north, east, down)` at this origin: about
    /// 1.11 cm, 0.75 cm and 1 mm at the default origin. Rounding errs by half of each.
    pub fn quantization(&self) -> [f64; 3] {
        [
            LAT_QUANTUM_M,
            LAT_QUANTUM_M * self.lat_deg.to_radians().cos(),
            ALT_QUANTUM_M,
        ]
    }
}

/// A vehicle state in MAVLink's frames: NED world, FRD body, radians and SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NedState {
    /// North, east, down (m).
    pub pos_ned: [f64; 3],
    /// North, east, down velocity (m/s).
    pub vel_ned: [f64; 3],
    /// Z-Y-X Euler angles of FRD in NED (rad).
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    /// Body rates `(p, q, r)` about F, R, D (rad/s).
    pub body_rates: [f64; 3],
}

/// The model's state (z up) in MAVLink's frames.
pub fn ned_from_model(s: &[f64; 12]) -> NedState {
    NedState {
        pos_ned: [s[0], -s[1], -s[2]],
        vel_ned: [s[3], -s[4], -s[5]],
        roll: s[6],
        pitch: -s[7],
        yaw: -s[8],
        body_rates: [s[9], -s[10], -s[11]],
    }
}

/// The exact inverse of [`ned_from_model`] (every map is a sign change).
pub fn model_from_ned(n: &NedState) -> [f64; 12] {
    [
        n.pos_ned[0],
        -n.pos_ned[1],
        -n.pos_ned[2],
        n.vel_ned[0],
        -n.vel_ned[1],
        -n.vel_ned[2],
        n.roll,
        -n.pitch,
        -n.yaw,
        n.body_rates[0],
        -n.body_rates[1],
        -n.body_rates[2],
    ]
}

/// The unit quaternion `[w, x, y, z]` of `Rz(yaw)·Ry(pitch)·Rx(roll)`.
pub fn quat_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll * 0.5).sin_cos();
    let (sp, cp) = (pitch * 0.5).sin_cos();
    let (sy, cy) = (yaw * 0.5).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// `q` scaled to unit length, or `None` if it is zero or not finite.
pub fn normalize_quat(q: [f64; 4]) -> Option<[f64; 4]> {
    let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    // Also refuses NaN and infinities: their norm is not a finite positive number.
    if !(norm.is_finite() && norm > f64::MIN_POSITIVE) {
        return None;
    }
    Some(q.map(|c| c / norm))
}

/// Z-Y-X Euler angles `(roll, pitch, yaw)` of `q` (normalised first), pitch in [−π/2, π/2] and
/// roll and yaw in [−π, π]. `None` for a zero or non-finite quaternion. Near ±90° pitch roll and
/// yaw are ill-conditioned (gimbal lock) but stay finite.
pub fn euler_from_quat(q: [f64; 4]) -> Option<(f64, f64, f64)> {
    let [w, x, y, z] = normalize_quat(q)?;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    // Rounding can push |sin pitch| a hair past 1, where asin is NaN.
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Some((roll, pitch, yaw))
}

/// `v` rotated by the unit quaternion `q` (`q·v·q*`), expanded as `v + 2w(u×v) + 2u×(u×v)`.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, ux, uy, uz] = q;
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let u = [ux, uy, uz];
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [
        v[0] + w * t[0] + ut[0],
        v[1] + w * t[1] + ut[1],
        v[2] + w * t[2] + ut[2],
    ]
}

/// A NED vector in the body frame FRD of attitude `q` (FRD→NED): `R(q)ᵀ·v`, as ODOMETRY carries
/// velocities in its child frame. `q` is normalised first; `None` if it is zero or not finite.
pub fn rotate_ned_to_frd(q: [f64; 4], v: [f64; 3]) -> Option<[f64; 3]> {
    let [w, x, y, z] = normalize_quat(q)?;
    Some(rotate([w, -x, -y, -z], v))
}

/// The inverse of [`rotate_ned_to_frd`]: an FRD vector in NED, `R(q)·v`.
pub fn rotate_frd_to_ned(q: [f64; 4], v: [f64; 3]) -> Option<[f64; 3]> {
    Some(rotate(normalize_quat(q)?, v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    type Mat = [[f64; 3]; 3];

    fn mul(a: &Mat, b: &Mat) -> Mat {
        let mut c = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        c
    }
    fn rx(a: f64) -> Mat {
        let (s, c) = a.sin_cos();
        [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    }
    fn ry(a: f64) -> Mat {
        let (s, c) = a.sin_cos();
        [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    }
    fn rz(a: f64) -> Mat {
        let (s, c) = a.sin_cos();
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    }
    fn zyx(roll: f64, pitch: f64, yaw: f64) -> Mat {
        mul(&rz(yaw), &mul(&ry(pitch), &rx(roll)))
    }
    fn mat_vec(m: &Mat, v: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| (0..3).map(|k| m[i][k] * v[k]).sum())
    }
    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }
    fn angle_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(2.0 * PI);
        d.min(2.0 * PI - d)
    }

    #[test]
    fn the_default_origin_is_px4s_sitl_home() {
        let o = Origin::default();
        assert_eq!(
            (o.lat_deg, o.lon_deg, o.alt_m),
            (47.397742, 8.545594, 488.0)
        );
    }

    #[test]
    fn an_origin_parses_from_lat_lon_alt() {
        let o: Origin = " 47.5, 8.25 ,400".parse().unwrap();
        assert_eq!(
            o,
            Origin {
                lat_deg: 47.5,
                lon_deg: 8.25,
                alt_m: 400.0
            }
        );
        assert_eq!(o.to_string().parse::<Origin>().unwrap(), o);
    }

    #[test]
    fn a_bad_origin_names_the_bad_part() {
        let msg = |s: &str| s.parse::<Origin>().unwrap_err().to_string();
        assert!(msg("1,2").contains("LAT,LON,ALT"));
        assert!(msg("1,2,3,4").contains("LAT,LON,ALT"));
        assert!(msg("x,2,3").contains("latitude"));
        assert!(msg("1,,3").contains("longitude"));
        assert!(msg("1,2,z").contains("altitude"));
        assert!(msg("91,2,3").contains("latitude"));
        assert!(msg("-90.5,2,3").contains("latitude"));
        assert!(msg("1,180.1,3").contains("longitude"));
        assert!(msg("NaN,2,3").contains("latitude"));
        assert!(msg("1,inf,3").contains("longitude"));
        assert!(msg("1,2,-inf").contains("altitude"));
        assert!("90,-180,0".parse::<Origin>().is_ok());
    }

    #[test]
    fn the_quantization_is_about_a_centimetre() {
        let [n, e, d] = Origin::default().quantization();
        assert!((n - 0.01113).abs() < 1e-5, "{n}");
        assert!((e - 0.00754).abs() < 1e-5, "{e}");
        assert_eq!(d, 1e-3);
    }

    #[test]
    fn the_origin_itself_maps_to_its_own_coordinates() {
        let o = Origin::default();
        assert_eq!(
            o.to_geodetic(0.0, 0.0, 0.0),
            (473_977_420, 85_455_940, 488_000)
        );
        let (n, e, d) = o.to_local(473_977_420, 85_455_940, 488_000);
        assert!(n.abs() < 1e-9 && e.abs() < 1e-9 && d.abs() < 1e-9);
    }

    #[test]
    fn geodetic_conversion_saturates_instead_of_panicking() {
        let o = Origin::default();
        let (lat, lon, alt) = o.to_geodetic(f64::NAN, f64::INFINITY, -1e300);
        assert_eq!((lat, lon, alt), (0, i32::MAX, i32::MAX));
        let pole = Origin {
            lat_deg: 90.0,
            lon_deg: 0.0,
            alt_m: 0.0,
        };
        let _ = pole.to_geodetic(1.0, 1.0, 1.0);
        let _ = pole.to_local(i32::MIN, i32::MAX, i32::MIN);
    }

    #[test]
    fn the_model_to_ned_map_is_the_rotation_about_x() {
        let (phi, theta, psi) = (0.3, -0.7, 2.1);
        let s: Mat = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
        let r_model = zyx(phi, theta, psi);
        let mut state = [0.0; 12];
        state[6..9].copy_from_slice(&[phi, theta, psi]);
        let n = ned_from_model(&state);
        let r_ned = zyx(n.roll, n.pitch, n.yaw);
        let srs = mul(&s, &mul(&r_model, &s));
        assert!(close(r_ned.as_flattened(), srs.as_flattened(), 1e-12));
    }

    #[test]
    fn the_quaternion_is_the_zyx_rotation() {
        let (roll, pitch, yaw) = (-1.1, 0.4, -2.9);
        let q = quat_from_euler(roll, pitch, yaw);
        let m = zyx(roll, pitch, yaw);
        for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -2.0, 5.0]] {
            let a = rotate_frd_to_ned(q, v).unwrap();
            assert!(close(&a, &mat_vec(&m, v), 1e-12), "{a:?}");
        }
    }

    #[test]
    fn a_zero_or_nan_quaternion_has_no_angles() {
        assert_eq!(euler_from_quat([0.0; 4]), None);
        assert_eq!(euler_from_quat([f64::NAN, 0.0, 0.0, 1.0]), None);
        assert_eq!(euler_from_quat([f64::INFINITY, 0.0, 0.0, 0.0]), None);
        assert_eq!(rotate_ned_to_frd([0.0; 4], [1.0, 0.0, 0.0]), None);
    }

    #[test]
    fn gimbal_lock_gives_finite_angles() {
        for pitch in [PI / 2.0, -PI / 2.0] {
            let (r, p, y) = euler_from_quat(quat_from_euler(0.2, pitch, 0.5)).unwrap();
            assert!(r.is_finite() && y.is_finite());
            assert!((p - pitch).abs() < 1e-6);
        }
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            euler_from_quat([s, 0.0, s * (1.0 + 1e-15), 0.0])
                .is_some_and(|(_, p, _)| p.is_finite())
        );
    }

    proptest! {
        #[test]
        fn model_and_ned_states_round_trip(s in proptest::array::uniform12(-1e4f64..1e4)) {
            let back = model_from_ned(&ned_from_model(&s));
            prop_assert!(close(&back, &s, 1e-12));
        }

        #[test]
        fn euler_angles_round_trip_through_the_quaternion(
            roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1, scale in 0.1f64..10.0
        ) {
            let q = quat_from_euler(roll, pitch, yaw).map(|c| c * scale);
            let (r, p, y) = euler_from_quat(q).unwrap();
            prop_assert!(angle_diff(r, roll) < 1e-9 && (p - pitch).abs() < 1e-9);
            prop_assert!(angle_diff(y, yaw) < 1e-9);
        }

        #[test]
        fn any_unit_quaternion_gives_finite_angles(q in proptest::array::uniform4(-1f64..1.0)) {
            if let Some((r, p, y)) = euler_from_quat(q) {
                prop_assert!(r.is_finite() && p.is_finite() && y.is_finite());
            }
        }

        #[test]
        fn frd_and_ned_rotations_are_inverse(
            roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1,
            v in proptest::array::uniform3(-100f64..100.0)
        ) {
            let q = quat_from_euler(roll, pitch, yaw);
            let frd = rotate_ned_to_frd(q, v).unwrap();
            let m = zyx(roll, pitch, yaw);
            let mt = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[j][i]));
            prop_assert!(close(&frd, &mat_vec(&mt, v), 1e-10));
            prop_assert!(close(&rotate_frd_to_ned(q, frd).unwrap(), &v, 1e-10));
        }

        #[test]
        fn geodetic_round_trip_is_within_half_a_unit(
            n in -1e4f64..1e4, e in -1e4f64..1e4, d in -1e4f64..1e4
        ) {
            let o = Origin::default();
            let (lat, lon, alt) = o.to_geodetic(n, e, d);
            let (n2, e2, d2) = o.to_local(lat, lon, alt);
            let q = o.quantization();
            prop_assert!((n2 - n).abs() <= 0.5 * q[0] + 1e-6);
            prop_assert!((e2 - e).abs() <= 0.5 * q[1] + 1e-6);
            prop_assert!((d2 - d).abs() <= 0.5 * q[2] + 1e-6);
        }
    }
}
