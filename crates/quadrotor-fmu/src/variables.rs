//! The quadrotor FMU's variables: their names (the run log's columns), value references,
//! causality and units, the one table the model description and the C functions both read.

use hil_plant::Params;

/// What a variable is to the FMU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Table I and the motor lag (`plant.*` of the configuration file).
    Parameter,
    /// The start position and yaw (the body starts at rest there).
    Start,
    /// A rotor speed command (rad/s).
    Input,
    /// The body's state, or the specific force an accelerometer reads.
    Output,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Variable {
    pub name: &'static str,
    pub vr: u32,
    pub kind: Kind,
    pub unit: &'static str,
    pub description: &'static str,
}

const fn v(
    name: &'static str,
    vr: u32,
    kind: Kind,
    unit: &'static str,
    description: &'static str,
) -> Variable {
    Variable {
        name,
        vr,
        kind,
        unit,
        description,
    }
}

use Kind::*;

/// Every variable, in the model description's order.
pub const VARIABLES: [Variable; 34] = [
    v("m", 0, Parameter, "kg", "mass"),
    v(
        "ix",
        1,
        Parameter,
        "kg.m2",
        "moment of inertia about body x",
    ),
    v(
        "iy",
        2,
        Parameter,
        "kg.m2",
        "moment of inertia about body y",
    ),
    v(
        "iz",
        3,
        Parameter,
        "kg.m2",
        "moment of inertia about body z",
    ),
    v(
        "b",
        4,
        Parameter,
        "N.s2",
        "lift coefficient: thrust of a rotor = b w^2",
    ),
    v(
        "d",
        5,
        Parameter,
        "N.m.s2",
        "drag coefficient: reaction torque of a rotor = d w^2",
    ),
    v(
        "l",
        6,
        Parameter,
        "m",
        "distance from the centre of mass to each rotor",
    ),
    v("g", 7, Parameter, "m/s2", "gravity"),
    v(
        "j_tp",
        8,
        Parameter,
        "kg.m2",
        "rotor inertia (gyroscopic term)",
    ),
    v("omega_max", 9, Parameter, "rad/s", "rotor speed limit"),
    v(
        "motor_tau",
        10,
        Parameter,
        "s",
        "motor time constant (0: no lag)",
    ),
    v("x0", 11, Start, "m", "start position x"),
    v("y0", 12, Start, "m", "start position y"),
    v("z0", 13, Start, "m", "start position z (up)"),
    v("psi0", 14, Start, "rad", "start yaw"),
    v("w1", 20, Input, "rad/s", "rotor 1 speed command"),
    v("w2", 21, Input, "rad/s", "rotor 2 speed command"),
    v("w3", 22, Input, "rad/s", "rotor 3 speed command"),
    v("w4", 23, Input, "rad/s", "rotor 4 speed command"),
    v("x", 30, Output, "m", "position x"),
    v("y", 31, Output, "m", "position y"),
    v("z", 32, Output, "m", "position z (up)"),
    v("vx", 33, Output, "m/s", "velocity x"),
    v("vy", 34, Output, "m/s", "velocity y"),
    v("vz", 35, Output, "m/s", "velocity z"),
    v("phi", 36, Output, "rad", "roll"),
    v("theta", 37, Output, "rad", "pitch"),
    v("psi", 38, Output, "rad", "yaw"),
    v("dphi", 39, Output, "rad/s", "roll rate"),
    v("dtheta", 40, Output, "rad/s", "pitch rate"),
    v("dpsi", 41, Output, "rad/s", "yaw rate"),
    v(
        "acc_x",
        42,
        Output,
        "m/s2",
        "specific force along body x (accelerometer)",
    ),
    v(
        "acc_y",
        43,
        Output,
        "m/s2",
        "specific force along body y (accelerometer)",
    ),
    v(
        "acc_z",
        44,
        Output,
        "m/s2",
        "specific force along body z (accelerometer)",
    ),
];

/// The first value reference of the inputs, the state outputs and the specific force.
pub const VR_W: u32 = 20;
pub const VR_STATE: u32 = 30;
pub const VR_ACC: u32 = 42;
/// FMI 3.0's independent variable, `time` (s).
pub const VR_TIME: u32 = 100;

/// A parameter's value in `p`, by value reference.
pub fn param(p: &Params, vr: u32) -> Option<f64> {
    Some(match vr {
        0 => p.m,
        1 => p.ix,
        2 => p.iy,
        3 => p.iz,
        4 => p.b,
        5 => p.d,
        6 => p.l,
        7 => p.g,
        8 => p.j_tp,
        9 => p.omega_max,
        10 => p.motor_tau,
        _ => return None,
    })
}

/// Sets a parameter of `p` by value reference; false if `vr` is not one.
pub fn set_param(p: &mut Params, vr: u32, value: f64) -> bool {
    let slot = match vr {
        0 => &mut p.m,
        1 => &mut p.ix,
        2 => &mut p.iy,
        3 => &mut p.iz,
        4 => &mut p.b,
        5 => &mut p.d,
        6 => &mut p.l,
        7 => &mut p.g,
        8 => &mut p.j_tp,
        9 => &mut p.omega_max,
        10 => &mut p.motor_tau,
        _ => return false,
    };
    *slot = value;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_are_named_as_the_run_logs_columns_and_references_are_unique() {
        let state: Vec<&str> = VARIABLES
            .iter()
            .filter(|v| v.kind == Output && v.vr < VR_ACC)
            .map(|v| v.name)
            .collect();
        assert_eq!(state, hil_plant::state::STATE_NAMES);
        for v in VARIABLES {
            assert_eq!(
                VARIABLES.iter().filter(|w| w.vr == v.vr).count(),
                1,
                "{}",
                v.name
            );
            if v.kind == Output && v.vr < VR_ACC {
                assert_eq!(
                    hil_plant::state::STATE_NAMES[(v.vr - VR_STATE) as usize],
                    v.name
                );
            }
        }
        let p = Params::default();
        let mut q = p;
        for vr in 0..=10 {
            assert!(set_param(&mut q, vr, param(&p, vr).unwrap() * 2.0));
        }
        assert_eq!(q.m, 2.0 * p.m);
        assert!(!set_param(&mut q, 11, 1.0));
    }
}
