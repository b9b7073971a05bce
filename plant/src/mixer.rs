//! The mixer of eq. (25): squared rotor speeds to thrust and moments, and its exact inverse.

use crate::params::Params;
use crate::state::{Inputs, RotorSpeeds};

/// `U = M·Ω²` with
/// `M = [[b, b, b, b], [0, −lb, 0, lb], [−lb, 0, lb, 0], [−d, d, −d, d]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    b: f64,
    lb: f64,
    d: f64,
}

impl Mixer {
    pub fn new(params: &Params) -> Self {
        Self {
            b: params.b,
            lb: params.l * params.b,
            d: params.d,
        }
    }

    /// Thrust and moments produced by rotors turning at `omega` (rad/s).
    #[inline]
    pub fn forward(&self, omega: &RotorSpeeds) -> Inputs {
        let w = omega.map(|o| o * o);
        self.forward_squared(&w)
    }

    /// Thrust and moments for squared rotor speeds `w` (rad²/s²).
    #[inline]
    pub fn forward_squared(&self, w: &[f64; 4]) -> Inputs {
        [
            self.b * (w[0] + w[1] + w[2] + w[3]),
            self.lb * (w[3] - w[1]),
            self.lb * (w[2] - w[0]),
            self.d * (-w[0] + w[1] - w[2] + w[3]),
        ]
    }

    /// The squared rotor speeds that produce `u` exactly (M⁻¹·u, in closed form). Entries may be
    /// negative when `u` is out of reach; see [`Mixer::rotor_speeds`].
    #[inline]
    pub fn inverse_squared(&self, u: &Inputs) -> [f64; 4] {
        let t = u[0] / (4.0 * self.b);
        let r = u[1] / (2.0 * self.lb);
        let p = u[2] / (2.0 * self.lb);
        let y = u[3] / (4.0 * self.d);
        [t - p - y, t - r + y, t + p - y, t + r + y]
    }

    /// Rotor speeds for `u`, each clamped to `[0, omega_max]`, and whether any was clamped.
    /// A non-finite request (NaN) gives 0 for that rotor and counts as clamped.
    #[inline]
    pub fn rotor_speeds(&self, u: &Inputs, omega_max: f64) -> (RotorSpeeds, bool) {
        let w = self.inverse_squared(u);
        let max_sq = omega_max * omega_max;
        let mut clamped = false;
        let omega = w.map(|wi| {
            // NaN fails every comparison, so it lands here too.
            if wi.is_nan() || wi < 0.0 {
                clamped = true;
                0.0
            } else if wi > max_sq {
                clamped = true;
                omega_max
            } else {
                wi.sqrt()
            }
        });
        (omega, clamped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn mixer_round_trip_recovers_the_squared_speeds(w in prop::array::uniform4(0.0f64..1.0e5)) {
            let m = Mixer::new(&Params::default());
            let back = m.inverse_squared(&m.forward_squared(&w));
            for i in 0..4 {
                prop_assert!((back[i] - w[i]).abs() <= 1e-9 * (1.0 + w[i]), "{back:?} vs {w:?}");
            }
        }

        #[test]
        fn inverse_then_forward_recovers_the_inputs(
            u1 in 0.0f64..20.0, u2 in -1.0f64..1.0, u3 in -1.0f64..1.0, u4 in -0.1f64..0.1
        ) {
            let m = Mixer::new(&Params::default());
            let u = [u1, u2, u3, u4];
            let back = m.forward_squared(&m.inverse_squared(&u));
            for i in 0..4 {
                prop_assert!((back[i] - u[i]).abs() <= 1e-12 * (1.0 + u[i].abs()), "{back:?} vs {u:?}");
            }
        }
    }

    #[test]
    fn hover_thrust_needs_the_papers_hover_speed_on_every_rotor() {
        let p = Params::default();
        let (omega, clamped) =
            Mixer::new(&p).rotor_speeds(&[p.m * p.g, 0.0, 0.0, 0.0], p.omega_max);
        assert!(!clamped);
        for o in omega {
            assert!((o - p.hover_rotor_speed()).abs() < 1e-9);
        }
    }

    #[test]
    fn out_of_reach_requests_are_clamped_and_nan_gives_zero() {
        let p = Params::default();
        let m = Mixer::new(&p);
        let (omega, clamped) = m.rotor_speeds(&[100.0, 0.0, 0.0, 0.0], p.omega_max);
        assert!(clamped);
        assert_eq!(omega, [p.omega_max; 4]);
        let (omega, clamped) = m.rotor_speeds(&[-1.0, 0.0, 0.0, 0.0], p.omega_max);
        assert!(clamped);
        assert_eq!(omega, [0.0; 4]);
        let (omega, clamped) = m.rotor_speeds(&[f64::NAN, 0.0, 0.0, 0.0], p.omega_max);
        assert!(clamped);
        assert_eq!(omega, [0.0; 4]);
    }
}
