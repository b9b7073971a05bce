//! The tracking error every law feeds back: the state minus the reference, the yaw error taken
//! the short way round.

use hil_plant::State;
use hil_plant::state::*;

use crate::reference::RefSample;

/// ψ folded into (−π, π], so that a yaw error never takes the long way round.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    // In range (the usual case) the angle is returned untouched, exactly and without an fmod.
    if a > -PI && a <= PI {
        return a;
    }
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w == -PI { PI } else { w }
}

/// χ − χ_ref, where χ_ref holds p_ref, v_ref, ψ_ref and ψ̇_ref (the yaw error wrapped).
#[inline]
pub fn tracking_error(x: &State, r: &RefSample) -> State {
    let mut e = *x;
    for i in 0..3 {
        e[X + i] -= r.p[i];
        e[VX + i] -= r.v[i];
    }
    e[PSI] = wrap_angle(x[PSI] - r.psi);
    e[DPSI] -= r.dpsi;
    e
}
