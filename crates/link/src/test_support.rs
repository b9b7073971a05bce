//! Fixtures the unit tests of the links share: a State with every field set, and a wait for a
//! condition to come true.

use std::time::{Duration, Instant};

use crate::messages::State;

/// A State whose fields all differ from zero, numbered `seq`.
pub fn state(seq: u64) -> State {
    State {
        seq,
        session: 7,
        step: seq,
        sim_time: seq as f64 * 1e-3,
        publish_ns: 1,
        flags: 3,
        _reserved: 0,
        x: [0.5; 12],
        omega: [200.0; 4],
    }
}

/// Asks `done` every millisecond until it says yes, for up to `within`.
pub fn soon(within: Duration, mut done: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + within;
    while Instant::now() < end {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}
