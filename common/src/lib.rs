//! What every process of the rig shares: the state layout, the messages and their topics, the
//! fixed-rate loop and its real-time setup, the references, the run log and the flight figures.

pub mod flight_stats;
pub mod reference;
pub mod runlog;
pub mod state;
pub mod timing;
