//! The one clock of the real-time loop: `CLOCK_MONOTONIC` in nanoseconds, with absolute sleeps.
//!
//! Every deadline in the project is an absolute `CLOCK_MONOTONIC` time in ns, so the loop never
//! drifts: sleeping *until* a time (`TIMER_ABSTIME`) rather than *for* a duration means a late
//! wake-up is not carried into the next period. `CLOCK_MONOTONIC` is not stepped by NTP or by a
//! change of the wall clock, and it is read through the vDSO (no system call).
//!
//! ```
//! use hil_loop::clock::{monotonic_ns, sleep_until_ns, spin_until_ns};
//!
//! let t0 = monotonic_ns();
//! sleep_until_ns(t0 + 200_000); // 200 µs from t0, wherever we are now
//! spin_until_ns(t0 + 300_000);
//! assert!(monotonic_ns() >= t0 + 300_000);
//! sleep_until_ns(t0); // a past deadline returns at once
//! ```

const NS_PER_S: u64 = 1_000_000_000;

/// `CLOCK_MONOTONIC` now, in ns.
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec. CLOCK_MONOTONIC always exists on Linux, so the
    // call cannot fail (EINVAL/EFAULT are the only errors it documents).
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    // Both fields are non-negative for CLOCK_MONOTONIC (time since boot).
    (ts.tv_sec as u64) * NS_PER_S + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute), or returns at once if it has
/// already passed.
///
/// Uses `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, restarted on `EINTR` with the same
/// absolute deadline (a signal handler cannot make it sleep too long or too short). The kernel
/// may wake the thread up to its timer slack (50 µs by default, 0 under `SCHED_FIFO`) late, plus
/// the time the CPU takes to come out of idle.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        // u64::MAX ns is ~584 years: the seconds always fit in time_t (i64).
        tv_sec: (deadline_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (deadline_ns % NS_PER_S) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        // clock_nanosleep returns the error number itself (it does not set errno). Only EINTR is
        // worth a retry; EINVAL cannot happen with a normalised timespec on CLOCK_MONOTONIC.
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Busy-waits until `CLOCK_MONOTONIC` reaches `deadline_ns`: no system call, no wake-up latency,
/// one CPU at 100 %.
#[inline]
pub fn spin_until_ns(deadline_ns: u64) {
    while monotonic_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// Context switches of the calling thread so far: (voluntary, involuntary). An involuntary
/// switch is the scheduler taking the CPU from a loop that wanted to keep it.
pub fn thread_context_switches() -> (u64, u64) {
    // Safety: getrusage fills the struct we own.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
    if rc != 0 {
        return (0, 0);
    }
    (ru.ru_nvcsw as u64, ru.ru_nivcsw as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_time_never_goes_backwards() {
        let mut prev = monotonic_ns();
        for _ in 0..10_000 {
            let now = monotonic_ns();
            assert!(now >= prev);
            prev = now;
        }
    }

    #[test]
    fn sleep_returns_no_earlier_than_the_deadline() {
        let deadline = monotonic_ns() + 1_000_000;
        sleep_until_ns(deadline);
        assert!(monotonic_ns() >= deadline);
    }

    #[test]
    fn sleep_to_a_past_deadline_returns() {
        // Returning at all is the behaviour under test: a deadline of 0 (boot) or one second ago
        // must not block.
        sleep_until_ns(0);
        sleep_until_ns(monotonic_ns().saturating_sub(NS_PER_S));
    }

    #[test]
    fn spin_returns_no_earlier_than_the_deadline() {
        let deadline = monotonic_ns() + 200_000;
        spin_until_ns(deadline);
        assert!(monotonic_ns() >= deadline);
        spin_until_ns(0);
    }
}
