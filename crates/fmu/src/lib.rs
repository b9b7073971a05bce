//! An FMU as a model the rig can step.
//!
//! FMI (the Modelica Association's Functional Mock-up Interface) is how plant models travel
//! between tools: Simulink, Dymola, OpenModelica, Amesim and PythonFMU export them. This crate
//! opens an FMU of FMI 2.0 or 3.0, checks that it can take the plant's fixed step, sets its
//! parameters, initializes it, and steps it with its inputs and outputs chosen by name: a
//! Co-Simulation FMU by its own solver (`doStep`), a Model Exchange one by the rig's classic
//! RK4 at the plant's step ([`Interface`]). The FMI calls are [fmi-rs]'s (by FMPy's authors);
//! what is the rig's is the choice of signals, the integration, the checks and the errors,
//! which name the file, the variable or the FMI call and its status.
//!
//! ```no_run
//! use hil_fmu::{FmuModel, FmuOptions};
//!
//! let mut o = FmuOptions::new(0.001);
//! o.params.push(("l".into(), 0.8));
//! let mut model = FmuModel::open("pendulum.fmu".as_ref(), &o).unwrap();
//! let mut u = model.input_starts();
//! let mut y = vec![0.0; model.outputs().len()];
//! for _ in 0..1000 {
//!     u[0] = 0.1;
//!     model.step(&u, &mut y).unwrap();
//! }
//! println!("{} = {} at t = {} s", model.outputs()[0].name, y[0], model.time());
//! ```
//!
//! [fmi-rs]: https://github.com/CATIA-Systems/fmi-rs

mod description;
mod error;
mod instance;
mod logger;
mod model;
mod rk4;

pub use description::{
    Causality, CoSimulation, ContinuousState, Description, FmiVersion, ModelExchange, Variable,
};
pub use error::{OpenError, StepError};
pub use instance::Interface;
pub use model::{FmuModel, FmuOptions, Signal, inspect};
