//! The paper's four laws and `lqi` (beyond the paper) behind one type, [`PaperController`], and
//! its step:
//! reference at t → law → inverse mixer → rotor limits. It is one [`crate::Controller`].

use std::fmt;
use std::str::FromStr;

use hil_plant::{Inputs, Mixer, Params, RotorSpeeds, State};
use thiserror::Error;

use crate::config::ControllerConfig;
use crate::controller::{Command, Controller};
use crate::dlqr::{self, DlqrDesign, DlqrLaw};
use crate::error::DesignError;
use crate::fl::{self, FlGains, FlLaw};
use crate::lqi::{self, LqiDesign, LqiLaw};
use crate::lqr::{self, LqrDesign, LqrLaw};
use crate::reference::{RefSample, Reference};
use crate::tracking::tracking_error;

/// Which control law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LawKind {
    /// Centralized LQR on the 12-state hover linearization.
    Lqr,
    /// Decentralized LQR: four subsystems, four CAREs.
    Dlqr,
    /// Feedback linearization with the desired-rate feedforward (stable).
    Fl,
    /// Feedback linearization as printed, no rate feedforward (unstable with Table II).
    FlPaper,
    /// LQR with integral action on the x, y, z and ψ errors (beyond the paper).
    Lqi,
}

impl LawKind {
    pub const ALL: [LawKind; 5] = [
        LawKind::Lqr,
        LawKind::Dlqr,
        LawKind::Fl,
        LawKind::FlPaper,
        LawKind::Lqi,
    ];

    pub fn name(self) -> &'static str {
        match self {
            LawKind::Lqr => "lqr",
            LawKind::Dlqr => "dlqr",
            LawKind::Fl => "fl",
            LawKind::FlPaper => "fl-paper",
            LawKind::Lqi => "lqi",
        }
    }
}

impl fmt::Display for LawKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown law `{0}`: expected one of lqr, dlqr, fl, fl-paper, lqi")]
pub struct UnknownLaw(pub String);

impl FromStr for LawKind {
    type Err = UnknownLaw;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LawKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownLaw(s.to_owned()))
    }
}

/// Everything a law was designed from, for `hil gains`.
#[derive(Debug, Clone)]
pub enum Design {
    Lqr(Box<LqrDesign>),
    Dlqr(Box<DlqrDesign>),
    Fl {
        gains: FlGains,
        rate_feedforward: bool,
    },
    Lqi(Box<LqiDesign>),
}

impl Design {
    pub fn new(
        kind: LawKind,
        params: &Params,
        cfg: &ControllerConfig,
    ) -> Result<Self, DesignError> {
        cfg.validate()?;
        Ok(match kind {
            LawKind::Lqr => Design::Lqr(Box::new(lqr::design(params, &cfg.lqr)?)),
            LawKind::Dlqr => Design::Dlqr(Box::new(dlqr::design(params, cfg)?)),
            LawKind::Fl => Design::Fl {
                gains: fl::design_gains(&cfg.fl)?,
                rate_feedforward: true,
            },
            LawKind::FlPaper => Design::Fl {
                gains: fl::design_gains(&cfg.fl)?,
                rate_feedforward: false,
            },
            LawKind::Lqi => Design::Lqi(Box::new(lqi::design(params, &cfg.lqi)?)),
        })
    }
}

/// A designed law, ready to step (with its own state, for `lqi`: its integrals).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Law {
    Lqr(LqrLaw),
    Dlqr(DlqrLaw),
    Fl(FlLaw),
    Lqi(LqiLaw),
}

impl Law {
    pub fn new(params: &Params, design: &Design) -> Self {
        match design {
            Design::Lqr(d) => Law::Lqr(LqrLaw::new(params, d)),
            Design::Dlqr(d) => Law::Dlqr(DlqrLaw::new(params, d)),
            Design::Fl {
                gains,
                rate_feedforward,
            } => Law::Fl(FlLaw::new(params, gains, *rate_feedforward)),
            Design::Lqi(d) => Law::Lqi(LqiLaw::new(params, d)),
        }
    }

    /// The thrust and moments the law asks for at time `t` (a law with a state, `lqi`, moves
    /// it on to `t`).
    #[inline]
    pub fn inputs(&mut self, t: f64, x: &State, r: &RefSample, omega: &RotorSpeeds) -> Inputs {
        match self {
            Law::Lqr(l) => l.inputs(&tracking_error(x, r)),
            Law::Dlqr(l) => l.inputs(&tracking_error(x, r)),
            Law::Fl(l) => l.inputs(x, r, omega),
            Law::Lqi(l) => l.inputs(t, &tracking_error(x, r)),
        }
    }
}

/// The paper's controller: a law, its reference and the nominal mixer. `step` allocates nothing.
///
/// ```
/// use hil_controller::{ControllerConfig, LawKind, PaperController, Reference};
/// use hil_plant::Params;
///
/// let params = Params::default();
/// let mut ctl = PaperController::new(LawKind::Lqr, &params, &ControllerConfig::default(), Reference::paper())
///     .unwrap();
/// // At rest at the start of the paper reference, the law asks for hover.
/// let cmd = ctl.step(0.0, &[0.0; 12], &[params.hover_rotor_speed(); 4]);
/// assert!((cmd.requested[0] - params.m * params.g).abs() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct PaperController {
    kind: LawKind,
    law: Law,
    design: Design,
    reference: Reference,
    mixer: Mixer,
    omega_max: f64,
}

impl PaperController {
    pub fn new(
        kind: LawKind,
        params: &Params,
        cfg: &ControllerConfig,
        reference: Reference,
    ) -> Result<Self, DesignError> {
        let design = Design::new(kind, params, cfg)?;
        Ok(Self {
            kind,
            law: Law::new(params, &design),
            design,
            reference,
            mixer: Mixer::new(params),
            omega_max: params.omega_max,
        })
    }

    /// The rotor command for state `x` measured at simulated time `t`, with the rotors at
    /// `omega` (for the gyroscopic terms).
    #[inline]
    pub fn step(&mut self, t: f64, x: &State, omega: &RotorSpeeds) -> Command {
        let r = self.reference.sample(t);
        self.step_with(t, &r, x, omega)
    }

    /// [`PaperController::step`] with the reference already sampled at t (a caller that needs it
    /// anyway saves sampling it twice; the command is the same, bit for bit).
    #[inline]
    pub fn step_with(&mut self, t: f64, r: &RefSample, x: &State, omega: &RotorSpeeds) -> Command {
        let requested = self.law.inputs(t, x, r, omega);
        let (omega, saturated) = self.mixer.rotor_speeds(&requested, self.omega_max);
        Command {
            omega,
            requested,
            saturated,
        }
    }

    pub fn kind(&self) -> LawKind {
        self.kind
    }

    pub fn design(&self) -> &Design {
        &self.design
    }

    pub fn reference(&self) -> &Reference {
        &self.reference
    }
}

impl Controller for PaperController {
    fn name(&self) -> &str {
        self.kind.name()
    }

    #[inline]
    fn step(&mut self, t: f64, x: &State, omega: &RotorSpeeds) -> Command {
        PaperController::step(self, t, x, omega)
    }

    fn reference(&self, t: f64) -> Option<RefSample> {
        Some(self.reference.sample(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracking::wrap_angle;

    #[test]
    fn wrapped_angles_stay_in_minus_pi_to_pi() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert_eq!(wrap_angle(0.25), 0.25);
    }

    #[test]
    fn law_names_round_trip_and_unknown_names_are_refused() {
        for k in LawKind::ALL {
            assert_eq!(k.name().parse::<LawKind>().unwrap(), k);
        }
        assert!(
            "pid"
                .parse::<LawKind>()
                .unwrap_err()
                .to_string()
                .contains("`pid`")
        );
    }
}
