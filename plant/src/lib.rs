//! The quadrotor plant: the corrected eq. (9) of Belkheiri et al. (see `ERRATA.md`), integrated
//! with a fixed-step RK4, driven by rotor speeds through the mixer of eq. (25).
//!
//! Conventions (ERRATA): world z up, Z-Y-X Euler angles, rotor 1 at +x, 2 at −y, 3 at −x, 4 at +y;
//! rotors 1 and 3 spin about +z_body. The state order is
//! `[x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]`, the inputs `[u1, u2, u3, u4]`
//! (thrust, roll, pitch and yaw moments).
//!
//! ```
//! use hil_plant::{Params, Plant, PlantOptions};
//!
//! let params = Params::default(); // Table I
//! let mut plant = Plant::new(params, PlantOptions::default()).unwrap();
//! let hover = params.hover_rotor_speed();
//! plant.set_rotor_command([hover; 4]).unwrap();
//! for _ in 0..1000 {
//!     plant.step();
//! }
//! // Hover is an equilibrium: one second later the body has not moved.
//! assert!(plant.state()[hil_plant::state::Z].abs() < 1e-9);
//! ```

pub mod body;
pub mod disturbance;
pub mod gust;
pub mod mixer;
pub mod model;
pub mod model_node;
pub mod node;
pub mod params;
pub mod plant;
pub mod quadrotor_model;
pub mod sensor;

/// The state layout is shared with every process, so it lives with the messages in `hil-link`.
pub use hil_link::state;

pub use disturbance::{Disturbance, DisturbanceConfig};
pub use mixer::Mixer;
pub use params::{ParamError, Params, PlantConfig};
pub use plant::{BadRotorCommand, Plant, PlantError, PlantOptions};
pub use state::{Inputs, RotorSpeeds, State};
