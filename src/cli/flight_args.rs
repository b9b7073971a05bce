//! The flight options every flying subcommand takes, so that a user gives one set of options.

use std::path::PathBuf;

use crate::config::Config;
use crate::sim::{Course, Flight, Timing};
use anyhow::Context;
use clap::{Args, ValueEnum};
use hil_controller::{LawKind, Reference};

use super::failure::{Failure, input};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LawArg {
    /// Centralized LQR, Q = 0.1·I12, R = diag(0.1, 10, 100, 10).
    Lqr,
    /// Decentralized LQR: four subsystems, each its own Riccati equation.
    Dlqr,
    /// Feedback linearization with the desired-rate feedforward (ERRATA 31).
    Fl,
    /// Feedback linearization as printed: unstable with the Table II gains.
    FlPaper,
    /// LQR with integral action on the x, y, z and ψ errors (beyond the paper), Q = 0.1·I16.
    Lqi,
}

/// The command-line name of a law.
pub fn law_name(l: LawArg) -> &'static str {
    LawKind::from(l).name()
}

impl From<LawArg> for LawKind {
    fn from(l: LawArg) -> Self {
        match l {
            LawArg::Lqr => LawKind::Lqr,
            LawArg::Dlqr => LawKind::Dlqr,
            LawArg::Fl => LawKind::Fl,
            LawArg::FlPaper => LawKind::FlPaper,
            LawArg::Lqi => LawKind::Lqi,
        }
    }
}

#[derive(Debug, Clone, Args)]
pub struct FlightArgs {
    /// Control law.
    #[arg(long, value_enum, default_value = "lqr")]
    pub law: LawArg,
    #[command(flatten)]
    pub course: CourseArgs,
}

/// The flight but the law: what every process of a run takes, a user's own controller too.
/// Each option may also come from its environment variable (`hil run --controller-cmd` passes
/// them so).
#[derive(Debug, Clone, Args)]
pub struct CourseArgs {
    /// `paper` (quintic segments through the paper's waypoints), `paper-step`, or a CSV file of
    /// waypoints `t,x,y,z,psi` joined by the same quintic.
    #[arg(
        long,
        default_value = "paper",
        value_name = "paper|paper-step|FILE.csv",
        env = "HIL_REFERENCE"
    )]
    pub reference: String,
    /// Flight duration (s).
    #[arg(
        long,
        default_value_t = 30.0,
        value_name = "S",
        allow_hyphen_values = true,
        env = "HIL_DURATION"
    )]
    pub duration: f64,
    /// Plant integration rate (Hz); the RK4 step is its inverse.
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        allow_hyphen_values = true,
        env = "HIL_PLANT_RATE"
    )]
    pub plant_rate: f64,
    /// Control rate (Hz); must divide the plant rate (zero-order hold in between).
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        allow_hyphen_values = true,
        env = "HIL_CONTROL_RATE"
    )]
    pub control_rate: f64,
    /// TOML file overriding Table I, the disturbances, the weights and the gains.
    #[arg(long, value_name = "FILE.toml", env = "HIL_CONFIG")]
    pub config: Option<PathBuf>,
}

impl CourseArgs {
    /// The same options as arguments, for a supervisor to pass on.
    pub fn to_args(&self) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "--reference".into(),
            self.reference.clone(),
            "--duration".into(),
            self.duration.to_string(),
            "--plant-rate".into(),
            self.plant_rate.to_string(),
            "--control-rate".into(),
            self.control_rate.to_string(),
        ];
        if let Some(c) = &self.config {
            v.extend(["--config".into(), c.display().to_string()]);
        }
        v
    }

    /// The same options as the environment variables they may come from, for a program of the
    /// user's that is not ours (`hil run --controller-cmd`).
    pub fn to_env(&self) -> Vec<(&'static str, String)> {
        let mut v = vec![
            ("HIL_REFERENCE", self.reference.clone()),
            ("HIL_DURATION", self.duration.to_string()),
            ("HIL_PLANT_RATE", self.plant_rate.to_string()),
            ("HIL_CONTROL_RATE", self.control_rate.to_string()),
        ];
        if let Some(c) = &self.config {
            v.push(("HIL_CONFIG", c.display().to_string()));
        }
        v
    }

    /// The course these options describe; every refusal is bad input.
    pub fn course(&self) -> Result<Course, Failure> {
        let config = Config::load(self.config.as_deref()).map_err(input)?;
        let reference = Reference::parse(&self.reference)
            .with_context(|| format!("--reference {}", self.reference))
            .map_err(input)?;
        let timing =
            Timing::new(self.plant_rate, self.control_rate, self.duration).map_err(input)?;
        Ok(Course {
            reference,
            timing,
            config,
        })
    }
}

impl FlightArgs {
    /// The same options as arguments, for a supervisor to pass on.
    pub fn to_args(&self) -> Vec<String> {
        let mut v: Vec<String> = vec!["--law".into(), law_name(self.law).into()];
        v.extend(self.course.to_args());
        v
    }

    /// The flight these options describe; every refusal is bad input.
    pub fn flight(&self) -> Result<Flight, Failure> {
        let c = self.course.course()?;
        Ok(Flight {
            law: self.law.into(),
            reference: c.reference,
            timing: c.timing,
            config: c.config,
        })
    }
}
