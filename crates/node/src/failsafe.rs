//! A plant's failsafe, kept the same way by every plant node (the quadrotor's, a model's): no
//! fresh command for the command timeout enters it, the next fresh command leaves it, and how
//! often and how long it lasted is counted and told as events.
//!
//! ```
//! use hil_node::failsafe::Failsafe;
//! use hil_record::events::spawn_logger;
//!
//! let (mut events, logger) = spawn_logger("plant", 16);
//! let mut f = Failsafe::default();
//! // 50 ms of silence under a 100 ms timeout: nothing yet.
//! assert!(!f.silent(50, 50, 100, false, 0.05, &mut events));
//! assert!(f.silent(150, 150, 100, false, 0.15, &mut events));
//! assert!(f.active());
//! f.fresh(400, 0.4, &mut events);
//! assert!(!f.active());
//! assert_eq!((f.entries(), f.exits(), f.longest_ns()), (1, 1, 250));
//! drop(events);
//! assert_eq!(logger.finish().get("failsafe_entered"), Some(&1));
//! ```

use hil_link::messages::flags;
use hil_record::events::{EventSink, LoopEvent};

/// Whether the plant is in failsafe, since when, and its counts. Allocation-free.
#[derive(Debug, Default, Clone)]
pub struct Failsafe {
    since: Option<u64>,
    entries: u64,
    exits: u64,
    longest_ns: u64,
}

impl Failsafe {
    pub fn active(&self) -> bool {
        self.since.is_some()
    }

    /// `FAILSAFE` while in it, for the plant's messages.
    #[inline]
    pub fn flag(&self) -> u32 {
        if self.active() { flags::FAILSAFE } else { 0 }
    }

    /// A fresh command at `now` (simulated time `sim_time`): leaves failsafe if in it.
    #[inline]
    pub fn fresh(&mut self, now: u64, sim_time: f64, events: &mut EventSink) {
        if let Some(since) = self.since.take() {
            let lasted = now - since;
            self.exits += 1;
            self.longest_ns = self.longest_ns.max(lasted);
            events.emit(LoopEvent::FailsafeLeft {
                sim_time,
                lasted_ns: lasted,
            });
        }
    }

    /// No fresh command at `now`, the last one `gap_ns` ago: enters failsafe past `timeout_ns`
    /// (true: just entered, the caller applies `zero` if asked), or keeps the longest up to date.
    #[inline]
    pub fn silent(
        &mut self,
        now: u64,
        gap_ns: u64,
        timeout_ns: u64,
        zero: bool,
        sim_time: f64,
        events: &mut EventSink,
    ) -> bool {
        match self.since {
            None if gap_ns > timeout_ns => {
                self.since = Some(now);
                self.entries += 1;
                events.emit(LoopEvent::FailsafeEntered {
                    sim_time,
                    silent_ns: gap_ns,
                    zero,
                });
                true
            }
            None => false,
            Some(since) => {
                self.longest_ns = self.longest_ns.max(now - since);
                false
            }
        }
    }

    /// The run ended at `now`: a failsafe still on counts up to here.
    pub fn finish(&mut self, now: u64) {
        if let Some(since) = self.since {
            self.longest_ns = self.longest_ns.max(now - since);
        }
    }

    pub fn entries(&self) -> u64 {
        self.entries
    }
    pub fn exits(&self) -> u64 {
        self.exits
    }
    pub fn longest_ns(&self) -> u64 {
        self.longest_ns
    }
}
