//! The controller: the paper's control laws for the quadrotor of `hil-plant`.
//!
//! * [`linearize`]: the tangent linearization at hover, A (12×12) and B (12×4).
//! * [`riccati`]: a CARE solver on nalgebra (matrix sign function + Newton–Kleinman).
//! * [`lqr`], [`dlqr`]: centralized and decentralized LQR.
//! * [`lqi`]: LQR with integral action on the x, y, z and ψ errors (beyond the paper).
//! * [`fl`]: feedback linearization, with (`fl`) and without (`fl-paper`) the rate feedforward.
//! * [`reference`]: the paper's trajectory, steps, or a waypoint file.
//! * [`controller`]: the [`Controller`] trait, what the controller process runs: the paper's laws
//!   ([`PaperController`], in [`law`]) or a user's own.
//!
//! ```
//! use hil_controller::{ControllerConfig, LawKind, PaperController, Reference};
//! use hil_plant::{Params, Plant, PlantOptions};
//!
//! let params = Params::default();
//! let mut ctl = PaperController::new(LawKind::Fl, &params, &ControllerConfig::default(), Reference::paper())
//!     .unwrap();
//! let mut plant = Plant::new(params, PlantOptions::default()).unwrap();
//! for _ in 0..12_000 {
//!     let cmd = ctl.step(plant.time(), plant.state(), plant.rotor_speeds());
//!     plant.set_rotor_command(cmd.omega).unwrap();
//!     plant.step();
//! }
//! // 12 s in, past the first waypoint (0.5, 1, 1) at 10 s: fl tracks within a few millimetres.
//! let r = ctl.reference().sample(plant.time());
//! let s = plant.state();
//! let err = ((s[0] - r.p[0]).powi(2) + (s[1] - r.p[1]).powi(2) + (s[2] - r.p[2]).powi(2)).sqrt();
//! assert!(err < 0.01, "{err}");
//! ```

pub mod config;
pub mod controller;
pub mod dlqr;
pub mod eigen;
pub mod error;
pub mod fl;
pub mod gains;
pub mod law;
pub mod linearize;
pub mod lqi;
pub mod lqr;
pub mod model_node;
pub mod node;
pub mod riccati;
pub mod tracking;

/// References live in `hil-reference`: the plant process logs them too.
pub use hil_reference as reference;

pub use config::{ConfigError, ControllerConfig};
pub use controller::{Command, Controller};
pub use error::DesignError;
pub use hil_model::{Model, ModelController};
pub use law::{Design, Law, LawKind, PaperController};
pub use reference::{RefSample, Reference, ReferenceError};
