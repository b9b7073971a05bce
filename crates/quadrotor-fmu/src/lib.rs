//! Our quadrotor as an FMU (FMI 3.0 or 2.0 Co-Simulation), for Simulink, Dymola, OpenModelica, FMPy or
//! any FMI importer: the same plant the rig flies (the corrected model of Belkheiri et al., one
//! RK4 step per communication step), its Table I parameters and start pose as FMI parameters,
//! the rotor speeds `w1`..`w4` (rad/s) as inputs, the state as outputs named as the run log's
//! columns (`x`, `y`, `z`, `vx`, ... `dpsi`) and the specific force (`acc_x`, `acc_y`, `acc_z`).
//!
//! The C functions are the cdylib `hil-quadrotor-fmu-library`'s (`library/`), over
//! [`instance::Instance`]; `hil fmu export` zips that library with a model description
//! ([`description::fmi3`], [`description::fmi2`]) and the start values of
//! [`description::start_values`] (`resources/`), which the library reads at instantiation, so
//! that the model description and the library agree whatever configuration exported them.

pub mod description;
pub mod instance;
pub mod variables;
