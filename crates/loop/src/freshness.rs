//! Late and lost: how long a loop went without a fresh sample from its peer.
//!
//! A tick at which no fresh sample had come is *late*: the loop holds the last one (the plant
//! its command, the controller its State) and counts the tick. Only a silence longer than the
//! watchdog's timeout makes the peer *lost* (the caller decides that from [`Freshness::gap`]).
//! Allocation-free after [`Freshness::new`].

use crate::histogram::LatencyHistogram;

/// The fresh samples of one peer, as a loop sees them.
#[derive(Debug)]
pub struct Freshness {
    last_fresh_ns: Option<u64>,
    late: u64,
    longest_gap_ns: u64,
    /// Time between two fresh samples.
    gaps: LatencyHistogram,
}

impl Default for Freshness {
    fn default() -> Self {
        Self::new()
    }
}

impl Freshness {
    pub fn new() -> Self {
        Self {
            last_fresh_ns: None,
            late: 0,
            longest_gap_ns: 0,
            gaps: LatencyHistogram::new(),
        }
    }

    /// A fresh sample at `now`.
    #[inline]
    pub fn fresh(&mut self, now: u64) {
        if let Some(last) = self.last_fresh_ns {
            let gap = now.saturating_sub(last);
            self.gaps.record(gap);
            self.longest_gap_ns = self.longest_gap_ns.max(gap);
        }
        self.last_fresh_ns = Some(now);
    }

    /// A tick that found no fresh sample (held by the zero-order hold).
    #[inline]
    pub fn late_tick(&mut self) {
        self.late += 1;
    }

    /// Whether a fresh sample has come yet.
    pub fn started(&self) -> bool {
        self.last_fresh_ns.is_some()
    }

    /// Time since the last fresh sample (0 before the first).
    #[inline]
    pub fn gap(&self, now: u64) -> u64 {
        self.last_fresh_ns.map_or(0, |l| now.saturating_sub(l))
    }

    /// The longest gap so far, the one still open at `now` included.
    pub fn longest_gap(&self, now: u64) -> u64 {
        self.longest_gap_ns.max(self.gap(now))
    }

    pub fn late(&self) -> u64 {
        self.late
    }

    pub fn gaps(&self) -> &LatencyHistogram {
        &self.gaps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_ticks_and_the_longest_gap_are_counted_and_the_open_gap_is_included() {
        let mut f = Freshness::new();
        assert!(!f.started());
        assert_eq!(f.gap(5), 0);
        f.fresh(1_000);
        f.fresh(2_000);
        f.late_tick();
        f.late_tick();
        f.fresh(5_000);
        assert_eq!(f.late(), 2);
        assert_eq!(f.longest_gap(5_000), 3_000);
        assert_eq!(f.longest_gap(20_000), 15_000);
        assert_eq!(f.gap(6_000), 1_000);
        assert_eq!(f.gaps().summary().count, 2);
    }
}
