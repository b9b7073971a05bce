//! The fixed-rate loop: absolute deadlines, a choice of waiting strategy, and overrun accounting.
//!
//! Tick `k` is due at `start + k·period` on `CLOCK_MONOTONIC` (u64 ns arithmetic, never
//! "now + period"), so lateness never accumulates into drift. [`Pacer::wait`] waits for the
//! current deadline, [`Pacer::finish_step`] marks the end of the work done for it. A tick whose
//! deadline passes while a step is still running (or while the thread had not even woken up for
//! the previous one) is *missed*: it counts as one overrun and is skipped, so the loop resumes at
//! the first deadline still in the future instead of running missed ticks back to back.
//!
//! Nothing on the loop's path allocates, locks or logs: the histograms in [`LoopStats`] are
//! allocated by [`Pacer::new`].
//!
//! ```
//! use hil_loop::pacer::{Pacer, PacerConfig, WaitStrategy};
//!
//! # fn main() -> Result<(), hil_loop::pacer::PacerError> {
//! let mut pacer = Pacer::new(PacerConfig::new(1_000_000, WaitStrategy::Hybrid))?; // 1 kHz
//! pacer.start();
//! for _ in 0..20 {
//!     let tick = pacer.wait();
//!     assert_eq!(tick.deadline_ns, pacer.start_ns() + tick.index * pacer.period_ns());
//!     // ... one step of work for tick.index ...
//!     pacer.finish_step();
//! }
//! let stats = pacer.stats();
//! assert_eq!(stats.steps, 20);
//! println!("wake-up lateness {:?}, overruns {}", stats.wake_late.summary(), stats.overruns);
//! # Ok(())
//! # }
//! ```

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::clock::{monotonic_ns, sleep_until_ns, spin_until_ns};
use crate::histogram::LatencyHistogram;

/// Default time [`WaitStrategy::Hybrid`] spins before a deadline: 100 µs.
///
/// A sleeping thread wakes up late by its timer slack (50 µs for a normal thread, none under
/// `SCHED_FIFO`) plus the time an idle vCPU takes to wake (about 35 µs on these VMs). Measured at
/// 1 kHz on the 2-core VM: plain sleeps woke 83 µs late at p50 and ~100 µs at p90 (normal
/// thread), 33 µs at p50 and ~65 µs at p99 under `SCHED_FIFO`. 100 µs absorbs that, costs 10 % of
/// a core at 1 kHz, and larger margins bought little: the remaining p99.9 (~200 µs) comes from the
/// host, which no margin short of spinning the whole period hides.
pub const DEFAULT_SPIN_MARGIN_NS: u64 = 100_000;

/// How [`Pacer::wait`] waits for a deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// `clock_nanosleep` to the deadline: no CPU used, woken late by the wake-up latency.
    Sleep,
    /// `clock_nanosleep` to the deadline minus the spin margin, then spin to the deadline.
    #[default]
    Hybrid,
    /// Busy-wait the whole period: the lowest lateness, one core at 100 %.
    Spin,
}

impl WaitStrategy {
    /// Every strategy, in the order of the names [`WaitStrategy::as_str`] gives.
    pub const ALL: [WaitStrategy; 3] = [
        WaitStrategy::Sleep,
        WaitStrategy::Hybrid,
        WaitStrategy::Spin,
    ];

    /// The name used on the command line, in configuration files and by `Display`.
    pub fn as_str(self) -> &'static str {
        match self {
            WaitStrategy::Sleep => "sleep",
            WaitStrategy::Hybrid => "hybrid",
            WaitStrategy::Spin => "spin",
        }
    }
}

impl fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A wait strategy name that is not `sleep`, `hybrid` or `spin`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown wait strategy `{value}`: expected one of sleep, hybrid, spin")]
pub struct ParseWaitStrategyError {
    /// The text that was refused.
    pub value: String,
}

impl FromStr for WaitStrategy {
    type Err = ParseWaitStrategyError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        WaitStrategy::ALL
            .into_iter()
            .find(|w| w.as_str() == s)
            .ok_or_else(|| ParseWaitStrategyError {
                value: s.to_owned(),
            })
    }
}

/// Why a [`Pacer`] cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacerError {
    /// A period of 0 would make every deadline the same instant (and the skip arithmetic divide
    /// by zero).
    #[error("invalid pacer period {period_ns} ns: the period must be at least 1 ns")]
    InvalidPeriod {
        /// The refused period.
        period_ns: u64,
    },
}

/// The rate and waiting strategy of a [`Pacer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PacerConfig {
    /// Period between deadlines, in ns (1 kHz: 1_000_000).
    pub period_ns: u64,
    /// How to wait for a deadline.
    pub wait: WaitStrategy,
    /// How long before a deadline [`WaitStrategy::Hybrid`] stops sleeping and starts spinning.
    pub spin_margin_ns: u64,
}

impl PacerConfig {
    /// `period_ns` with the given strategy and [`DEFAULT_SPIN_MARGIN_NS`].
    pub fn new(period_ns: u64, wait: WaitStrategy) -> Self {
        Self {
            period_ns,
            wait,
            spin_margin_ns: DEFAULT_SPIN_MARGIN_NS,
        }
    }
}

/// One tick handed out by [`Pacer::wait`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Index `k` of the deadline `start + k·period` (missed ticks make it jump).
    pub index: u64,
    /// The absolute deadline waited for, `CLOCK_MONOTONIC` ns.
    pub deadline_ns: u64,
    /// When the wait returned, `CLOCK_MONOTONIC` ns.
    pub woke_ns: u64,
}

/// What a [`Pacer`] measured. Histograms are in ns.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Ticks handed out by [`Pacer::wait`].
    pub steps: u64,
    /// Deadlines missed, one per missed tick (a step 3.1 periods long misses 3).
    pub overruns: u64,
    /// Wake-up lateness: `woke − deadline`, 0 when early.
    pub wake_late: LatencyHistogram,
    /// Time between successive wake-ups, from the second tick on.
    pub period: LatencyHistogram,
    /// Step time: from the wake-up to [`Pacer::finish_step`].
    pub step: LatencyHistogram,
}

impl LoopStats {
    /// Forgets all counts and recorded values.
    pub fn reset(&mut self) {
        self.steps = 0;
        self.overruns = 0;
        self.wake_late.reset();
        self.period.reset();
        self.step.reset();
    }
}

/// Number of deadlines `next_deadline_ns + j·period_ns` (j ≥ 0) that have passed at `now_ns`.
///
/// A deadline equal to `now_ns` has not passed: its tick can still run on time. Adding this to a
/// tick index gives the index of the first deadline still ahead.
#[inline]
pub fn missed_ticks(next_deadline_ns: u64, now_ns: u64, period_ns: u64) -> u64 {
    if now_ns <= next_deadline_ns || period_ns == 0 {
        return 0;
    }
    // ceil((now − next) / period) without overflow: the deadlines next, next + period, ... that
    // are strictly below now.
    (now_ns - next_deadline_ns - 1) / period_ns + 1
}

/// A fixed-rate loop on absolute `CLOCK_MONOTONIC` deadlines. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Pacer {
    cfg: PacerConfig,
    start_ns: u64,
    /// Index of the next deadline [`Pacer::wait`] waits for.
    next_index: u64,
    started: bool,
    /// The tick whose step is running (between `wait` and `finish_step`).
    open_step: Option<Tick>,
    prev_woke_ns: Option<u64>,
    stats: LoopStats,
}

impl Pacer {
    /// A pacer for `cfg`; allocates its histograms. Refuses a zero period.
    pub fn new(cfg: PacerConfig) -> Result<Self, PacerError> {
        if cfg.period_ns == 0 {
            return Err(PacerError::InvalidPeriod {
                period_ns: cfg.period_ns,
            });
        }
        Ok(Self {
            cfg,
            start_ns: 0,
            next_index: 0,
            started: false,
            open_step: None,
            prev_woke_ns: None,
            stats: LoopStats::default(),
        })
    }

    /// Starts the schedule now: tick 0 is due at once.
    pub fn start(&mut self) {
        self.start_at(monotonic_ns());
    }

    /// Starts the schedule at `t0_ns` (`CLOCK_MONOTONIC`): tick `k` is due at `t0_ns + k·period`.
    ///
    /// A `t0_ns` in the past counts the deadlines already gone as missed at the first wait. The
    /// statistics are kept; clear them with [`Pacer::reset_stats`].
    pub fn start_at(&mut self, t0_ns: u64) {
        self.start_ns = t0_ns;
        self.next_index = 0;
        self.started = true;
        self.open_step = None;
        self.prev_woke_ns = None;
    }

    /// Waits for the next deadline with the configured strategy and hands out its tick.
    ///
    /// Records the wake-up lateness and the period. If the wake-up is so late that later
    /// deadlines have passed too (the process was descheduled or stopped), each of them counts as
    /// an overrun and the next tick is the first one still ahead. Ends the previous step first if
    /// [`Pacer::finish_step`] was not called; starts the schedule now if it was not started.
    pub fn wait(&mut self) -> Tick {
        if !self.started {
            self.start();
        }
        if self.open_step.is_some() {
            self.finish_step();
        }
        let index = self.next_index;
        let deadline_ns = self.deadline_of(index);
        match self.cfg.wait {
            WaitStrategy::Sleep => sleep_until_ns(deadline_ns),
            WaitStrategy::Hybrid => {
                sleep_until_ns(deadline_ns.saturating_sub(self.cfg.spin_margin_ns));
                spin_until_ns(deadline_ns);
            }
            WaitStrategy::Spin => spin_until_ns(deadline_ns),
        }
        let woke_ns = monotonic_ns();

        self.stats.steps += 1;
        self.stats
            .wake_late
            .record(woke_ns.saturating_sub(deadline_ns));
        if let Some(prev) = self.prev_woke_ns {
            self.stats.period.record(woke_ns.saturating_sub(prev));
        }
        self.prev_woke_ns = Some(woke_ns);

        // Deadlines after this one that already passed while we were not running are missed.
        let missed = missed_ticks(self.deadline_of(index + 1), woke_ns, self.cfg.period_ns);
        self.stats.overruns += missed;
        self.next_index = index + 1 + missed;

        let tick = Tick {
            index,
            deadline_ns,
            woke_ns,
        };
        self.open_step = Some(tick);
        tick
    }

    /// Ends the step started by the last [`Pacer::wait`]: records its duration, counts each
    /// deadline it ran past as an overrun and moves the next tick to the first deadline still
    /// ahead. Returns the number of ticks this step missed (0 if no step was open).
    pub fn finish_step(&mut self) -> u64 {
        let Some(tick) = self.open_step.take() else {
            return 0;
        };
        let now_ns = monotonic_ns();
        self.stats.step.record(now_ns.saturating_sub(tick.woke_ns));
        let missed = missed_ticks(
            self.deadline_of(self.next_index),
            now_ns,
            self.cfg.period_ns,
        );
        self.stats.overruns += missed;
        self.next_index += missed;
        missed
    }

    /// What was measured so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Clears the counts and histograms (keeps the schedule).
    pub fn reset_stats(&mut self) {
        self.stats.reset();
        self.prev_woke_ns = None;
    }

    /// The configured period, in ns.
    pub fn period_ns(&self) -> u64 {
        self.cfg.period_ns
    }

    /// The configuration.
    pub fn config(&self) -> &PacerConfig {
        &self.cfg
    }

    /// `CLOCK_MONOTONIC` time of tick 0, ns (0 before the pacer is started).
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Index of the tick the next [`Pacer::wait`] will hand out.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// Deadline of the tick the next [`Pacer::wait`] will hand out, `CLOCK_MONOTONIC` ns.
    ///
    /// While a step is open this may still move later, if the step runs past it.
    pub fn next_deadline_ns(&self) -> u64 {
        self.deadline_of(self.next_index)
    }

    /// `start + k·period`, saturating (u64 ns last ~584 years, so it never does in practice).
    #[inline]
    fn deadline_of(&self, index: u64) -> u64 {
        self.start_ns
            .saturating_add(index.saturating_mul(self.cfg.period_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn pacer(period_ns: u64, wait: WaitStrategy) -> Pacer {
        Pacer::new(PacerConfig::new(period_ns, wait)).expect("a non-zero period is accepted")
    }

    #[test]
    fn nothing_is_missed_before_or_at_the_deadline() {
        assert_eq!(missed_ticks(1000, 0, 100), 0);
        assert_eq!(missed_ticks(1000, 999, 100), 0);
        assert_eq!(missed_ticks(1000, 1000, 100), 0);
    }

    #[test]
    fn overruns_are_counted_per_missed_tick() {
        // Just past a deadline: that one is missed.
        assert_eq!(missed_ticks(1000, 1001, 100), 1);
        // Exactly on the following deadline: only the first has passed.
        assert_eq!(missed_ticks(1000, 1100, 100), 1);
        assert_eq!(missed_ticks(1000, 1101, 100), 2);
        // A 3.1 ms step starting on its 1 ms deadline d runs past d+1, d+2 and d+3.
        let d = 5 * MS;
        assert_eq!(missed_ticks(d + MS, d + 3_100_000, MS), 3);
        // A 3.5-period step: 3 missed, the next tick is d+4.
        assert_eq!(missed_ticks(d + MS, d + 3_500_000, MS), 3);
    }

    #[test]
    fn missed_tick_arithmetic_does_not_overflow() {
        assert_eq!(missed_ticks(0, u64::MAX, 1), u64::MAX);
        assert_eq!(missed_ticks(0, u64::MAX, u64::MAX), 1);
        assert_eq!(missed_ticks(u64::MAX, u64::MAX, 1), 0);
        assert_eq!(missed_ticks(0, 10, 0), 0);
    }

    #[test]
    fn a_zero_period_is_refused_with_its_value() {
        let err = Pacer::new(PacerConfig::new(0, WaitStrategy::Sleep)).expect_err("0 is refused");
        assert_eq!(err, PacerError::InvalidPeriod { period_ns: 0 });
        assert!(err.to_string().contains("0 ns"));
    }

    #[test]
    fn wait_strategies_parse_display_and_serialise_by_name() {
        for w in WaitStrategy::ALL {
            assert_eq!(w.to_string().parse::<WaitStrategy>(), Ok(w));
            let json = serde_json::to_string(&w).expect("serialises");
            assert_eq!(json, format!("\"{w}\""));
        }
        assert_eq!(WaitStrategy::default(), WaitStrategy::Hybrid);
        let err = "busy".parse::<WaitStrategy>().expect_err("unknown name");
        let msg = err.to_string();
        assert!(msg.contains("`busy`"), "{msg}");
        assert!(msg.contains("sleep, hybrid, spin"), "{msg}");
        assert_eq!(
            PacerConfig::new(MS, WaitStrategy::Spin).spin_margin_ns,
            DEFAULT_SPIN_MARGIN_NS
        );
    }

    #[test]
    fn deadlines_are_absolute_multiples_of_the_period_from_start() {
        let mut p = pacer(MS, WaitStrategy::Hybrid);
        let t0 = monotonic_ns() + 2 * MS;
        p.start_at(t0);
        assert_eq!(p.next_deadline_ns(), t0);
        let mut prev = None;
        for _ in 0..20 {
            let tick = p.wait();
            assert_eq!(tick.deadline_ns, t0 + tick.index * MS);
            assert!(tick.woke_ns >= tick.deadline_ns);
            if let Some(prev) = prev {
                assert!(tick.index > prev);
            }
            prev = Some(tick.index);
            p.finish_step();
            assert_eq!(p.next_deadline_ns(), t0 + p.next_index() * MS);
        }
    }

    #[test]
    fn the_first_tick_runs_at_once_after_start() {
        let mut p = pacer(10_000 * MS, WaitStrategy::Sleep); // 10 s: waiting would be seen
        p.start();
        let tick = p.wait();
        assert_eq!(tick.index, 0);
        assert_eq!(tick.deadline_ns, p.start_ns());
        assert_eq!(p.finish_step(), 0);
        assert_eq!(p.next_index(), 1);
        assert_eq!(p.next_deadline_ns(), p.start_ns() + 10_000 * MS);
    }

    #[test]
    fn a_real_clock_loop_counts_every_tick() {
        let mut p = pacer(MS, WaitStrategy::Hybrid);
        p.start();
        let start = p.start_ns();
        let mut last_index = None;
        let mut before_last_finish = start;
        for _ in 0..200 {
            let tick = p.wait();
            if let Some(last) = last_index {
                assert!(tick.index > last, "tick indices increase");
            }
            last_index = Some(tick.index);
            before_last_finish = monotonic_ns();
            p.finish_step();
        }
        let end = monotonic_ns();
        let s = p.stats();
        assert_eq!(s.steps, 200);
        assert_eq!(s.wake_late.count(), 200);
        assert_eq!(s.period.count(), 199);
        assert_eq!(s.step.count(), 200);
        // Every deadline from 0 to the next one was either run or counted as missed ...
        assert_eq!(s.steps + s.overruns, p.next_index());
        // ... and that next deadline is the first one ahead of the last finish_step.
        let ticks = s.steps + s.overruns;
        assert!(ticks * MS >= before_last_finish - start);
        assert!((ticks - 1) * MS <= end - start);
    }

    #[test]
    fn a_step_of_three_and_a_half_periods_misses_three_ticks() {
        // A long period leaves half a period (10 ms) of slack for a noisy machine.
        let period = 20 * MS;
        let mut p = pacer(period, WaitStrategy::Sleep);
        p.start();
        let tick = p.wait();
        assert_eq!(tick.index, 0);
        sleep_until_ns(tick.deadline_ns + 3 * period + period / 2);
        assert_eq!(p.finish_step(), 3);
        assert_eq!(p.stats().overruns, 3);
        let next = p.wait();
        assert_eq!(next.index, tick.index + 4);
        assert_eq!(next.deadline_ns, p.start_ns() + 4 * period);
        assert!(next.woke_ns >= next.deadline_ns);
        p.finish_step();
        assert_eq!(p.stats().steps, 2);
        assert_eq!(p.stats().steps + p.stats().overruns, p.next_index());
    }

    #[test]
    fn a_late_wake_up_counts_each_passed_deadline_and_skips_ahead() {
        // Starting 5.5 periods ago is what a wake-up 5.5 periods late (say after SIGSTOP) looks
        // like: tick 0 runs late, deadlines 1..=5 have passed, tick 6 is next.
        let period = 1_000 * MS;
        let mut p = pacer(period, WaitStrategy::Sleep);
        let t0 = monotonic_ns().saturating_sub(5 * period + period / 2);
        p.start_at(t0);
        let tick = p.wait();
        assert_eq!(tick.index, 0);
        assert_eq!(tick.deadline_ns, t0);
        assert_eq!(p.stats().overruns, 5);
        assert_eq!(p.next_index(), 6);
        // The wake-up lateness is measured against the deadline waited for, not hidden.
        assert!(p.stats().wake_late.summary().max >= 5 * period);
        // The step itself is short: it misses nothing more.
        assert_eq!(p.finish_step(), 0);
        assert_eq!(p.stats().overruns, 5);
        assert_eq!(p.next_deadline_ns(), t0 + 6 * period);
    }

    #[test]
    fn wait_without_finish_step_closes_the_step_itself() {
        let mut p = pacer(MS, WaitStrategy::Spin);
        p.start();
        for _ in 0..5 {
            p.wait();
        }
        assert_eq!(p.stats().steps, 5);
        assert_eq!(p.stats().step.count(), 4);
        assert_eq!(p.finish_step(), 0);
        assert_eq!(p.stats().step.count(), 5);
        // No step open: nothing to finish.
        assert_eq!(p.finish_step(), 0);
        assert_eq!(p.stats().step.count(), 5);
    }
}
