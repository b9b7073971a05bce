//! The `hil` command line's library: configuration, the one-process simulation, the run log and
//! its figures. The binary (`src/main.rs`) only parses arguments and prints.

pub mod config;
pub mod flight_stats;
pub mod plot;
pub mod runlog;
pub mod sim;
