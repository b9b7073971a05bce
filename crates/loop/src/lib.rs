//! The fixed-rate loop's parts, as every process of the rig uses them: the one clock
//! (`CLOCK_MONOTONIC`, absolute sleeps), the pacer that keeps a loop on its deadlines, the
//! real-time set-up (pinning, SCHED_FIFO, mlockall), the rates and length of a flight, the sync
//! modes, late-versus-lost bookkeeping, the shutdown flag, latency histograms, and the allocation
//! counter that proves the hot path allocates nothing.
//!
//! Owns: time and pacing. May not touch: messages, transports, files. It imports no other crate
//! of the rig, so the transports (`hil-link`) and the record (`hil-record`) may build on it.
//! Where the loop is paced: [`pacer`]; where a process asks for real time: [`rt`].
//!
//! ```
//! use hil_loop::pacer::{Pacer, PacerConfig, WaitStrategy};
//!
//! // Ten ticks of a 1 kHz loop, sleeping to each absolute deadline.
//! let mut pacer = Pacer::new(PacerConfig::new(1_000_000, WaitStrategy::Sleep)).unwrap();
//! pacer.start();
//! for _ in 0..10 {
//!     pacer.wait();
//!     pacer.finish_step();
//! }
//! assert_eq!(pacer.stats().steps, 10);
//! assert_eq!(pacer.stats().period.count(), 9);
//! ```

pub mod alloc_count;
pub mod clock;
pub mod freshness;
pub mod histogram;
pub mod pacer;
pub mod rt;
pub mod shutdown;
pub mod sync;
pub mod timing;
