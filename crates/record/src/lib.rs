//! What a flight leaves behind: the events of every loop (structured records, and the
//! rate-limited human lines made from them), the run log (CSV), the MCAP recording and the live
//! Foxglove view, the channels both carry, the flight's figures against its reference, and the
//! final report of a process.
//!
//! Owns: everything written about a flight, always off the real-time loop: the loop pushes into
//! wait-free rings ([`events::EventSink`], [`log_writer::RowSink`]) and threads of this crate do
//! the encoding and the I/O. May import the loop's parts, the messages and the references; never
//! a transport's ports.
//!
//! ```
//! use hil_record::runlog::{RunRow, write_header, write_row};
//!
//! let mut out = Vec::new();
//! write_header(&mut out).unwrap();
//! write_row(&mut out, &RunRow::default()).unwrap();
//! assert_eq!(String::from_utf8(out).unwrap().lines().count(), 2);
//! ```

pub mod events;
pub mod flight_channels;
pub mod flight_stats;
pub mod foxglove_live;
pub mod log_writer;
pub mod mcap_log;
pub mod recording;
pub mod report;
pub mod runlog;
pub mod signal_log;
