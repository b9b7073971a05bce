//! State and input vectors, and the index of every component.

/// `[x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]`, SI units (m, m/s, rad, rad/s).
pub type State = [f64; 12];
/// `[u1, u2, u3, u4]`: total thrust (N) and the roll, pitch, yaw moments (N·m) on the body.
pub type Inputs = [f64; 4];
/// `[Ω1, Ω2, Ω3, Ω4]` in rad/s.
pub type RotorSpeeds = [f64; 4];

pub const X: usize = 0;
pub const Y: usize = 1;
pub const Z: usize = 2;
pub const VX: usize = 3;
pub const VY: usize = 4;
pub const VZ: usize = 5;
pub const PHI: usize = 6;
pub const THETA: usize = 7;
pub const PSI: usize = 8;
pub const DPHI: usize = 9;
pub const DTHETA: usize = 10;
pub const DPSI: usize = 11;

/// Names in state order, as used in CSV headers and messages.
pub const STATE_NAMES: [&str; 12] = [
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi",
];

/// The state of a body hovering at `(x, y, z)` with yaw `psi`.
pub fn at_rest(x: f64, y: f64, z: f64, psi: f64) -> State {
    let mut s = [0.0; 12];
    s[X] = x;
    s[Y] = y;
    s[Z] = z;
    s[PSI] = psi;
    s
}
