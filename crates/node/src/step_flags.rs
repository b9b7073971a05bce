//! The flags a plant's sample carries at its step, the same for every plant (the quadrotor's,
//! a model's): `REQUEST` on the steps a control update is due, `END_OF_RUN` from the flight's
//! last step on, `LOCKSTEP` in lockstep.
//!
//! ```
//! use hil_link::messages::flags;
//! use hil_loop::sync::SyncMode;
//! use hil_loop::timing::Timing;
//! use hil_node::step_flags::step_flags;
//!
//! let t = Timing::new(1000.0, 500.0, 0.01).unwrap(); // 10 steps, a control update every 2
//! assert_eq!(step_flags(&t, SyncMode::Free, 1, 0), 0);
//! assert_eq!(step_flags(&t, SyncMode::Free, 2, 0), flags::REQUEST);
//! assert_eq!(
//!     step_flags(&t, SyncMode::Lockstep, 10, flags::FAILSAFE),
//!     flags::FAILSAFE | flags::REQUEST | flags::END_OF_RUN | flags::LOCKSTEP
//! );
//! ```

use hil_link::messages::flags;
use hil_loop::sync::SyncMode;
use hil_loop::timing::Timing;

/// The flags of the sample of step `k` of a flight of `timing` under `sync`, with `extra`.
#[inline]
pub fn step_flags(timing: &Timing, sync: SyncMode, k: u64, extra: u32) -> u32 {
    let mut f = extra;
    if k.is_multiple_of(timing.ratio) {
        f |= flags::REQUEST;
    }
    if k >= timing.steps {
        f |= flags::END_OF_RUN;
    }
    if sync == SyncMode::Lockstep {
        f |= flags::LOCKSTEP;
    }
    f
}
