//! When a loop says how it goes: a `status` event every
//! [`STATUS_EVERY_NS`](hil_record::events::STATUS_EVERY_NS) of its clock, whatever its rate.

use hil_record::events::STATUS_EVERY_NS;

/// The next time a loop's status is due.
#[derive(Debug, Default, Clone, Copy)]
pub struct StatusTimer {
    next_ns: u64,
}

impl StatusTimer {
    /// Whether a status is due at `now_ns`; if so, the next one is due a period later.
    #[inline]
    pub fn due(&mut self, now_ns: u64) -> bool {
        if now_ns < self.next_ns {
            return false;
        }
        self.next_ns = now_ns + STATUS_EVERY_NS;
        true
    }
}
