//! The `hil` command line's library: configuration, the one-process simulation, sweeps of it,
//! the run log and its figures. The binary (`src/main.rs`) only parses arguments and prints.

pub mod config;
pub mod plot;
pub mod sim;
pub mod sweep;
pub mod sweep_plot;

/// Shared with the processes; re-exported where `hil sim` users found them.
pub use hil_common::{flight_stats, runlog};
