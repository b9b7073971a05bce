//! Waiting for one message from the peer, by the loop's wait strategy, with a timeout and an
//! ear for the shutdown flag: `spin` polls, `sleep` sleeps on the peer's event, `hybrid` polls
//! for a short while and then sleeps.
//!
//! A `hybrid` waiter that knows when the message is due ([`Schedule`]: a triggered controller
//! knows the plant publishes on its k·T grid) sleeps on the clock until just before it and polls
//! from there ([`wait_for_due`]): it takes the State as a spinner would, at a small part of a
//! core, instead of sleeping on the event and paying the wake-up of an idle vCPU (~70 µs here).

use std::time::Duration;

use crate::link::{Link, LinkError};
use hil_loop::clock::{monotonic_ns, sleep_until_ns};
use hil_loop::pacer::WaitStrategy;
use hil_loop::shutdown::Shutdown;

/// How long `hybrid` polls before it sleeps on the event: about one round trip of the peer's
/// answer, so an answer that comes at once is taken without a wake-up.
pub const HYBRID_POLL_NS: u64 = 50_000;
/// How long `spin` polls before it wakes the peer once: a spinner does not wake its peer with
/// each message (a spinning peer does not need it, and it costs a syscall), so a peer that
/// sleeps on the event instead would hear of the message only on its own fallback (10 ms, 1000
/// times a spinning pair's round trip). An answer that has not come by then is taken as one
/// from a sleeping peer, and the peer is woken; a spinning peer has answered long before.
pub const NUDGE_AFTER_NS: u64 = HYBRID_POLL_NS;
/// Polls between two clock reads while spinning.
const SPIN_POLLS_PER_CLOCK: u32 = 32;
/// The longest single sleep, so that the shutdown flag is seen promptly.
const MAX_SLEEP: Duration = Duration::from_millis(10);

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Waited<T> {
    Got(T),
    TimedOut,
    Interrupted,
}

/// When the peer's next message is due, learnt from the messages themselves. The peer sends on
/// its grid of ticks `origin + j·period`, each message a little after its tick (its wake-up, its
/// work), and may skip ticks it missed (an overrun), so a message's own counter does not say
/// which tick it was: only its time does. The estimate is the earlier of two: the grid of the
/// earliest message seen (the anchor: lateness only ever adds, so the message that comes
/// earliest on the grid has the best phase), and the last message's time plus the ticks to go
/// (right whenever the last message was on time, whatever happened to the anchor). A message
/// that comes later than `MISSES_TO_RESET` predictions in a row (the peer's grid moved: its
/// phase was taken from a message so late it looked early) resets the anchor to it. A new
/// session (a restarted peer) starts over.
///
/// Only a message sent on our own clock can tell: one stamped after it was received, or
/// received more than a period after it was stamped (a peer on another host, whose monotonic
/// clock is not ours; or a very late one), is not taken, and with none taken nothing is due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    period_ns: u64,
    /// A send time on the grid's phase, and the last send time seen.
    anchor_ns: Option<u64>,
    last_ns: u64,
    /// Messages in a row that came after the tolerance of their prediction.
    misses: u32,
    session: u64,
}

/// Late predictions in a row before the anchor is taken from the newest message.
const MISSES_TO_RESET: u32 = 3;

impl Schedule {
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            anchor_ns: None,
            last_ns: 0,
            misses: 0,
            session: 0,
        }
    }

    /// A message of `session`, stamped `sent_ns`, was received at `received_ns`; it had been
    /// predicted at `predicted_ns` (if it was) with `tolerance_ns` either side.
    #[inline]
    pub fn observe(
        &mut self,
        session: u64,
        sent_ns: u64,
        received_ns: u64,
        predicted: Option<(u64, u64)>,
    ) {
        if session != self.session {
            self.session = session;
            self.anchor_ns = None;
            self.misses = 0;
        }
        if sent_ns > received_ns || received_ns - sent_ns > self.period_ns {
            return;
        }
        match predicted {
            Some((due, tolerance)) if sent_ns > due.saturating_add(tolerance) => self.misses += 1,
            _ => self.misses = 0,
        }
        let t = self.period_ns;
        self.anchor_ns = match self.anchor_ns {
            // Later on the grid than the anchor by less than half a period: as late as it, or
            // later. More than half: earlier than the anchor's tick, the better phase.
            Some(a)
                if sent_ns >= a && (sent_ns - a) % t <= t / 2 && self.misses < MISSES_TO_RESET =>
            {
                Some(a)
            }
            _ => {
                self.misses = 0;
                Some(sent_ns)
            }
        };
        self.last_ns = sent_ns;
    }

    /// When the message `ticks` ticks after the last one seen is due (`None` before one).
    #[inline]
    pub fn due_ns(&self, ticks: u64) -> Option<u64> {
        let a = self.anchor_ns?;
        let t = self.period_ns;
        // The tick the last message belongs to on the anchor's grid: the nearest at or below.
        let j = (self.last_ns - a) / t;
        let on_grid = a + (j + ticks) * t;
        Some(on_grid.min(self.last_ns + ticks * t))
    }
}

/// [`wait_for`], for a message due at `due_ns` (if known): `hybrid` sleeps on the clock until
/// `margin_ns` before it, polls until `margin_ns` after it, and only then sleeps on the event as
/// [`wait_for`] does. A message that comes before the wake-up is taken at the wake-up: the
/// schedule is the peer's own, so it never comes earlier than due. Other strategies, or no
/// `due_ns`, are [`wait_for`] itself.
#[inline]
pub fn wait_for_due<O, T, L, F>(
    link: &L,
    wait: WaitStrategy,
    due_ns: Option<u64>,
    margin_ns: u64,
    timeout_ns: u64,
    shutdown: &Shutdown,
    mut wanted: F,
) -> Result<Waited<T>, LinkError>
where
    L: Link<O, T>,
    F: FnMut(&T) -> bool,
{
    let start = monotonic_ns();
    let Some(due) = due_ns.filter(|_| wait == WaitStrategy::Hybrid) else {
        return wait_for(link, wait, timeout_ns, shutdown, wanted);
    };
    let deadline = start.saturating_add(timeout_ns);
    let wake = due.saturating_sub(margin_ns).min(deadline);
    // Asleep in slices of MAX_SLEEP at most, so that a shutdown is seen promptly.
    let mut now = start;
    while now < wake {
        if shutdown.requested() {
            return Ok(Waited::Interrupted);
        }
        sleep_until_ns(wake.min(now + MAX_SLEEP.as_nanos() as u64));
        now = monotonic_ns();
    }
    // Polled from there until `margin_ns` after it is due, as `spin` waits; the peer is not
    // waiting for us then (it publishes on its own clock): no nudge.
    let spin_until = due.saturating_add(margin_ns).min(deadline);
    let polled = wait_nudging(
        link,
        WaitStrategy::Spin,
        spin_until.saturating_sub(now),
        shutdown,
        false,
        &mut wanted,
    )?;
    if !matches!(polled, Waited::TimedOut) {
        return Ok(polled);
    }
    // Not there when due: the peer is late (or has skipped ticks). The rest as `sleep` waits.
    let left = deadline.saturating_sub(monotonic_ns());
    wait_for(link, WaitStrategy::Sleep, left, shutdown, wanted)
}

/// Takes messages from `link` until `wanted` says one is the awaited one (every message is
/// shown to it, so it can count or refuse the others), for at most `timeout_ns`. A `spin` wait
/// wakes the peer once after [`NUDGE_AFTER_NS`] without the awaited message: the peer may be
/// asleep on the event of our last message.
#[inline]
pub fn wait_for<O, T, L, F>(
    link: &L,
    wait: WaitStrategy,
    timeout_ns: u64,
    shutdown: &Shutdown,
    wanted: F,
) -> Result<Waited<T>, LinkError>
where
    L: Link<O, T>,
    F: FnMut(&T) -> bool,
{
    wait_nudging(
        link,
        wait,
        timeout_ns,
        shutdown,
        wait == WaitStrategy::Spin,
        wanted,
    )
}

/// [`wait_for`], nudging the peer or not.
#[inline]
fn wait_nudging<O, T, L, F>(
    link: &L,
    wait: WaitStrategy,
    timeout_ns: u64,
    shutdown: &Shutdown,
    nudge: bool,
    mut wanted: F,
) -> Result<Waited<T>, LinkError>
where
    L: Link<O, T>,
    F: FnMut(&T) -> bool,
{
    let start = monotonic_ns();
    let deadline = start.saturating_add(timeout_ns);
    let mut polls = 0u32;
    let mut nudge_at = nudge.then(|| start.saturating_add(NUDGE_AFTER_NS));
    loop {
        while let Some(msg) = link.receive()? {
            if wanted(&msg) {
                return Ok(Waited::Got(msg));
            }
        }
        // Reading the clock costs as much as a poll on a VM: a spinner looks at it every
        // SPIN_POLLS_PER_CLOCK polls only (a few hundred nanoseconds late on its timeout).
        polls = polls.wrapping_add(1);
        if wait == WaitStrategy::Spin && !polls.is_multiple_of(SPIN_POLLS_PER_CLOCK) {
            std::hint::spin_loop();
            continue;
        }
        let now = monotonic_ns();
        if now >= deadline {
            return Ok(Waited::TimedOut);
        }
        if shutdown.requested() {
            return Ok(Waited::Interrupted);
        }
        if nudge_at.is_some_and(|at| now >= at) {
            link.wake_peer()?;
            nudge_at = None;
        }
        let sleep = match wait {
            WaitStrategy::Spin => false,
            WaitStrategy::Hybrid => now - start >= HYBRID_POLL_NS,
            WaitStrategy::Sleep => true,
        };
        if sleep {
            let left = Duration::from_nanos(deadline - now).min(MAX_SLEEP);
            link.wait(left)?;
        } else {
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    const T: u64 = 1_000_000;

    /// A peer whose answer (the number 7) is there from `answers_at_ns` on (never: `u64::MAX`);
    /// it counts the times it was woken.
    struct Peer {
        answers_at_ns: u64,
        woken: Cell<u32>,
    }

    impl Peer {
        fn answering_after(delay_ns: u64) -> Self {
            Self {
                answers_at_ns: monotonic_ns().saturating_add(delay_ns),
                woken: Cell::new(0),
            }
        }
    }

    impl Link<u32, u32> for Peer {
        fn send(&self, _: u32) -> Result<(), LinkError> {
            Ok(())
        }
        fn wake_peer(&self) -> Result<(), LinkError> {
            self.woken.set(self.woken.get() + 1);
            Ok(())
        }
        fn receive(&self) -> Result<Option<u32>, LinkError> {
            Ok((monotonic_ns() >= self.answers_at_ns).then_some(7))
        }
        fn wait(&self, timeout: Duration) -> Result<bool, LinkError> {
            std::thread::sleep(timeout.min(Duration::from_micros(100)));
            Ok(false)
        }
        fn peer_present(&self) -> bool {
            true
        }
        fn transport(&self) -> &'static str {
            "test"
        }
    }

    #[test]
    fn a_spinning_wait_wakes_a_silent_peer_once_and_a_prompt_one_never() {
        for (answers_after, got, woken) in [(u64::MAX, Waited::TimedOut, 1), (0, Waited::Got(7), 0)]
        {
            let peer = Peer::answering_after(answers_after);
            let shutdown = Shutdown::manual();
            let waited = wait_for(&peer, WaitStrategy::Spin, 2 * T, &shutdown, |_| true);
            assert_eq!(waited.unwrap(), got);
            assert_eq!(
                peer.woken.get(),
                woken,
                "answering after {answers_after} ns"
            );
        }
    }

    #[test]
    fn a_sleeping_wait_never_nudges_its_peer() {
        for wait in [WaitStrategy::Sleep, WaitStrategy::Hybrid] {
            let peer = Peer::answering_after(u64::MAX);
            let got = wait_for(&peer, wait, T, &Shutdown::manual(), |_| true);
            assert_eq!(got.unwrap(), Waited::TimedOut);
            assert_eq!(peer.woken.get(), 0, "{wait}");
        }
    }

    #[test]
    fn a_hybrid_wait_polling_around_a_due_message_does_not_nudge() {
        // The peer publishes on its own clock: polling for it wakes nobody.
        let peer = Peer::answering_after(u64::MAX);
        let due = monotonic_ns() + 200_000;
        let got = wait_for_due(
            &peer,
            WaitStrategy::Hybrid,
            Some(due),
            150_000,
            T,
            &Shutdown::manual(),
            |_| true,
        );
        assert_eq!(got.unwrap(), Waited::TimedOut);
        assert_eq!(peer.woken.get(), 0);
    }

    #[test]
    fn the_schedule_takes_the_phase_of_the_earliest_message_on_the_grid() {
        let mut s = Schedule::new(T);
        assert_eq!(s.due_ns(1), None);
        // Tick 13 ms, sent 40 µs after it; then tick 14 ms only 5 µs after.
        s.observe(7, 13 * T + 40_000, 13 * T + 42_000, None);
        assert_eq!(s.due_ns(1), Some(14 * T + 40_000));
        s.observe(7, 14 * T + 5_000, 14 * T + 6_000, None);
        assert_eq!(s.due_ns(1), Some(15 * T + 5_000));
        assert_eq!(s.due_ns(4), Some(18 * T + 5_000));
        // A later one, later on its tick, does not move the phase back.
        s.observe(7, 15 * T + 90_000, 15 * T + 91_000, None);
        assert_eq!(s.due_ns(1), Some(16 * T + 5_000));
    }

    #[test]
    fn ticks_the_peer_skipped_do_not_move_the_grid() {
        let mut s = Schedule::new(T);
        s.observe(1, 10 * T + 3_000, 10 * T + 4_000, None);
        // An overrun: the peer skipped ticks 11 to 16 and sent on tick 17, a little late.
        s.observe(
            1,
            17 * T + 20_000,
            17 * T + 21_000,
            Some((11 * T + 3_000, 100_000)),
        );
        assert_eq!(s.due_ns(1), Some(18 * T + 3_000));
    }

    #[test]
    fn a_message_so_late_it_looked_early_is_undone_by_the_messages_after_it() {
        let mut s = Schedule::new(T);
        s.observe(1, 10 * T + 2_000, 10 * T + 3_000, None);
        // 700 µs late: on the grid, 300 µs before tick 12. Taken as the phase: the next message
        // is predicted late (it is read late, once)...
        s.observe(1, 11 * T + 700_000, 11 * T + 701_000, None);
        assert_eq!(s.due_ns(1), Some(12 * T + 700_000));
        // ... and the ones after it early (their reader falls back to the event)...
        s.observe(1, 12 * T + 2_000, 12 * T + 3_000, None);
        assert_eq!(s.due_ns(1), Some(12 * T + 700_000));
        // ... until, after a few later than predicted in a row, the phase is theirs again.
        for k in 13..13 + u64::from(MISSES_TO_RESET) {
            let due = s.due_ns(1).unwrap();
            s.observe(1, k * T + 2_000, k * T + 3_000, Some((due, 100)));
        }
        assert_eq!(
            s.due_ns(1),
            Some((13 + u64::from(MISSES_TO_RESET)) * T + 2_000)
        );
    }

    #[test]
    fn a_new_session_starts_the_schedule_over() {
        let mut s = Schedule::new(T);
        s.observe(1, 10 * T, 10 * T + 1_000, None);
        s.observe(2, 50 * T + 300_000, 50 * T + 301_000, None);
        assert_eq!(s.due_ns(1), Some(51 * T + 300_000));
    }

    #[test]
    fn messages_stamped_on_another_clock_leave_nothing_due() {
        let mut s = Schedule::new(T);
        // Stamped after it was received: not our clock.
        s.observe(1, 5 * T, 4 * T, None);
        // Received seconds after its stamp: another clock, or too late to tell anything.
        s.observe(1, 5 * T, 5_000 * T, None);
        assert_eq!(s.due_ns(3), None);
    }
}
