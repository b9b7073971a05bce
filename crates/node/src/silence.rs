//! A controller's watch on its plant's silence, kept the same way by every controller node
//! (the quadrotor's, a model's): the fresh samples (`hil_loop::freshness`), the plant *lost*
//! past the state timeout (an event, counted; never before its first sample), *back* at its
//! next sample, and an error past the peer timeout.
//!
//! ```
//! use hil_node::silence::Silence;
//! use hil_record::events::spawn_logger;
//!
//! let (mut events, logger) = spawn_logger("controller", 16);
//! let mut s = Silence::default();
//! s.start(0);
//! s.heard(10, 1, "plant", &mut events);
//! // 150 ns of silence: lost past 100, an error only past 1000.
//! assert!(s.check(160, 1000, 100, "plant", &mut events).is_ok());
//! assert!(s.lost());
//! s.heard(200, 2, "plant", &mut events);
//! assert!(!s.lost());
//! let too_long = s.check(1300, 1000, 100, "plant", &mut events).unwrap_err();
//! assert_eq!((too_long.silent_ns, too_long.last_step), (1100, 2));
//! drop(events);
//! assert_eq!(logger.finish().get("peer_back"), Some(&1));
//! ```

use hil_link::link::Link;
use hil_loop::freshness::Freshness;
use hil_record::events::{EventSink, LoopEvent, Status};

use crate::peer::PeerBook;

/// The plant has been silent past the peer timeout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TooLong {
    pub silent_ns: u64,
    /// The plant step of the last sample heard.
    pub last_step: u64,
}

/// The plant's samples as they come, and its silences. Allocation-free.
#[derive(Debug, Default)]
pub struct Silence {
    /// Fresh samples: late ticks, gaps.
    pub samples: Freshness,
    waiting_since_ns: u64,
    last_step: u64,
    lost: bool,
    lost_count: u64,
}

impl Silence {
    /// The loop starts waiting at `now` (the peer timeout counts from here until a sample).
    pub fn start(&mut self, now: u64) {
        self.waiting_since_ns = now;
    }

    /// A fresh sample of plant step `step`, read at `now`.
    #[inline]
    pub fn heard(&mut self, now: u64, step: u64, peer: &'static str, events: &mut EventSink) {
        if self.lost {
            events.emit(LoopEvent::PeerBack {
                peer,
                silent_ns: self.samples.gap(now),
            });
            self.lost = false;
        }
        self.samples.fresh(now);
        self.last_step = step;
    }

    /// Silence at `now`: lost past `lost_after_ns` (once a sample has come), an error past
    /// `peer_timeout_ns`.
    #[inline]
    pub fn check(
        &mut self,
        now: u64,
        peer_timeout_ns: u64,
        lost_after_ns: u64,
        peer: &'static str,
        events: &mut EventSink,
    ) -> Result<(), TooLong> {
        let silent = if self.samples.started() {
            self.samples.gap(now)
        } else {
            now.saturating_sub(self.waiting_since_ns)
        };
        if silent > peer_timeout_ns {
            return Err(TooLong {
                silent_ns: silent,
                last_step: self.last_step,
            });
        }
        if self.samples.started() && !self.lost && silent > lost_after_ns {
            self.lost = true;
            self.lost_count += 1;
            events.emit(LoopEvent::PeerLost {
                peer,
                silent_ns: silent,
                last_step: self.last_step,
            });
        }
        Ok(())
    }

    /// Whether the plant is lost now.
    pub fn lost(&self) -> bool {
        self.lost
    }
    /// How often it was lost.
    pub fn lost_count(&self) -> u64 {
        self.lost_count
    }

    /// A controller's status at `now`: its `steps` (answers sent) up to `sim_time`, what this
    /// watch saw of the plant and what `peer` and `link` refused. A controller moves no body:
    /// no commands applied, no position.
    #[inline]
    pub fn status<Out, In>(
        &self,
        peer: &PeerBook,
        link: &impl Link<Out, In>,
        sim_time: f64,
        steps: u64,
        overruns: u64,
        now: u64,
    ) -> Status {
        Status {
            sim_time,
            steps,
            overruns,
            late: self.samples.late(),
            longest_gap_ns: self.samples.longest_gap(now),
            stale: peer.stale(),
            rejected: peer.rejected(link),
            failsafe: self.lost,
            failsafe_entries: self.lost_count,
            commands_applied: 0,
            position_error_m: None,
            z_m: None,
        }
    }
}
