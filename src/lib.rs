//! The `hil` command line's library: its subcommands ([`cli`]), configuration, the one-process
//! simulation, sweeps of it, the run log and its figures. The binary (`src/main.rs`) only installs the
//! counting allocator and calls [`cli`]; a user's own controller program calls
//! [`controller_main`] to be a controller process with the options of `hil controller`.

pub mod cli;
pub mod config;
pub mod open_loop;
pub mod plot;
pub mod sim;
pub mod sweep;
pub mod sweep_plot;

/// Shared with the processes; re-exported where `hil sim` users found them.
pub use hil_record::{flight_stats, runlog};

pub use cli::controller::controller_main;
pub use cli::model_controller::model_controller_main;
