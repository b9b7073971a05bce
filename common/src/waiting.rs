//! Waiting for one message from the peer, by the loop's wait strategy, with a timeout and an
//! ear for the shutdown flag: `spin` polls, `sleep` sleeps on the peer's event, `hybrid` polls
//! for a short while and then sleeps.

use std::time::Duration;

use crate::clock::monotonic_ns;
use crate::link::{Link, LinkError};
use crate::pacer::WaitStrategy;
use crate::shutdown::Shutdown;

/// How long `hybrid` polls before it sleeps on the event: about one round trip of the peer's
/// answer, so an answer that comes at once is taken without a wake-up.
pub const HYBRID_POLL_NS: u64 = 50_000;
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

/// Takes messages from `link` until `wanted` says one is the awaited one (every message is
/// shown to it, so it can count or refuse the others), for at most `timeout_ns`.
#[inline]
pub fn wait_for<O, T, L, F>(
    link: &L,
    wait: WaitStrategy,
    timeout_ns: u64,
    shutdown: &Shutdown,
    mut wanted: F,
) -> Result<Waited<T>, LinkError>
where
    L: Link<O, T>,
    F: FnMut(&T) -> bool,
{
    let start = monotonic_ns();
    let deadline = start.saturating_add(timeout_ns);
    let mut polls = 0u32;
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
