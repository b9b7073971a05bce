//! What every process of the rig shares: the state layout, the messages and their topics, the
//! fixed-rate loop and its real-time setup, the references, the run log and the flight figures,
//! and the recording of a flight (MCAP, the live Foxglove view).

pub mod alloc_count;
pub mod clock;
pub mod contract;
pub mod events;
pub mod flight_channels;
pub mod flight_stats;
pub mod foxglove_live;
pub mod freshness;
pub mod histogram;
pub mod ipc;
pub mod link;
pub mod log_writer;
pub mod mcap_log;
pub mod messages;
pub mod pacer;
pub mod recording;
pub mod reference;
pub mod report;
pub mod rt;
pub mod runlog;
pub mod shutdown;
pub mod state;
pub mod supervisor;
pub mod sync;
#[cfg(test)]
mod test_support;
pub mod timing;
pub mod topics;
pub mod waiting;
#[cfg(feature = "zenoh")]
pub mod zenoh_link;
