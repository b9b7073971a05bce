//! The quadrotor FMU's shared library: the C functions of FMI 3.0 ([`fmi3`]) and 2.0 ([`fmi2`])
//! Co-Simulation, each translating a call into [`hil_quadrotor_fmu::instance::Instance`]'s and
//! its refusal into a status and a message through the importer's logger.

mod fmi2;
mod fmi3;
