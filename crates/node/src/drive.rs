//! The one loop every node runs: turn after turn, paced by a [`Pacer`] or driven by its peer,
//! until the node says it is done or a signal comes. The node supplies only its turn (what it
//! receives, admits, steps and publishes) and its last words on a signal.
//!
//! What the drive does the same way for every node, so that a fix to it is made once:
//! the pacer is started with the loop and each turn's step is closed in it (its duration, its
//! overruns); the signal is looked at between turns, never inside one; and the allocation
//! counter is armed over the whole loop and disarmed however it ends, an error included.
//!
//! ```
//! use hil_loop::shutdown::Shutdown;
//! use hil_node::drive::{Flow, Turn, Turns, drive};
//!
//! // A node that counts to three, driven flat out (no pacer).
//! struct Count(u64);
//! impl Turns for Count {
//!     type Error = std::convert::Infallible;
//!     fn turn(&mut self, turn: Turn) -> Result<Flow, Self::Error> {
//!         self.0 += 1;
//!         Ok(if turn.index == 2 { Flow::End("completed") } else { Flow::Go })
//!     }
//! }
//! let mut node = Count(0);
//! let ended = drive(&mut node, None, &Shutdown::manual()).unwrap();
//! assert_eq!((ended.how, node.0), ("completed", 3));
//! ```

use hil_loop::alloc_count;
use hil_loop::clock::monotonic_ns;
use hil_loop::pacer::Pacer;
use hil_loop::shutdown::Shutdown;

/// One turn of a node's loop, as the drive hands it out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Turn {
    /// The pacer's tick index when paced (missed ticks make it jump), else the turns before
    /// this one.
    pub index: u64,
    /// When the turn began: the pacer's wake-up, else the clock at the turn's start (ns).
    pub woke_ns: u64,
    /// Paced only: how late the pacer woke, and its overruns so far.
    pub late_ns: Option<u64>,
    pub overruns: Option<u64>,
}

/// What the node says at the end of a turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Another turn.
    Go,
    /// Done, and how the run ended (`completed`, `diverged`, `end-of-run`, `signal`...).
    End(&'static str),
}

/// What a node does in its loop.
pub trait Turns {
    type Error;
    /// One turn: receive, admit, step, publish, status. Must not allocate, lock or log.
    fn turn(&mut self, turn: Turn) -> Result<Flow, Self::Error>;
    /// A signal came between turns: the node's last words (the last state logged, the end of
    /// the run told to its peer) before the loop ends `signal`.
    fn stopped(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// How a node's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ended {
    pub how: &'static str,
    /// What the allocation counter counted over the loop (0 is the only right answer); `None`
    /// if the loop never ran.
    pub allocations: Option<u64>,
}

impl Ended {
    /// A run that ended `how` before its loop began (a signal while it waited for its peer).
    pub fn before_loop(how: &'static str) -> Self {
        Self {
            how,
            allocations: None,
        }
    }
}

/// Disarms the allocation counter however the loop is left.
struct Counting;

impl Counting {
    fn arm() -> Self {
        alloc_count::arm();
        Self
    }

    fn disarm(self, how: &'static str) -> Ended {
        std::mem::forget(self);
        Ended {
            how,
            allocations: Some(alloc_count::disarm()),
        }
    }
}

impl Drop for Counting {
    fn drop(&mut self) {
        alloc_count::disarm();
    }
}

/// Runs `node` turn after turn until it ends or `shutdown` is requested: paced by `pacer`
/// (started here) or, without one, as fast as the node's own waits let it.
pub fn drive<N: Turns>(
    node: &mut N,
    mut pacer: Option<&mut Pacer>,
    shutdown: &Shutdown,
) -> Result<Ended, N::Error> {
    if let Some(p) = pacer.as_deref_mut() {
        p.start();
    }
    let counting = Counting::arm();
    let mut index = 0;
    loop {
        if shutdown.requested() {
            node.stopped()?;
            return Ok(counting.disarm("signal"));
        }
        let turn = match pacer.as_deref_mut() {
            Some(p) => {
                let tick = p.wait();
                Turn {
                    index: tick.index,
                    woke_ns: tick.woke_ns,
                    late_ns: Some(tick.woke_ns.saturating_sub(tick.deadline_ns)),
                    overruns: Some(p.stats().overruns),
                }
            }
            None => Turn {
                index,
                woke_ns: monotonic_ns(),
                late_ns: None,
                overruns: None,
            },
        };
        index += 1;
        let flow = node.turn(turn)?;
        if let Some(p) = pacer.as_deref_mut() {
            p.finish_step();
        }
        if let Flow::End(how) = flow {
            return Ok(counting.disarm(how));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_loop::pacer::{PacerConfig, WaitStrategy};

    /// Ends after `turns` turns, or fails on turn `fail_at`; counts its last words.
    struct Node {
        turns: u64,
        fail_at: Option<u64>,
        seen: Vec<Turn>,
        stopped: u32,
        shutdown_at: Option<(u64, Shutdown)>,
    }

    impl Node {
        fn new(turns: u64) -> Self {
            Self {
                turns,
                fail_at: None,
                seen: Vec::with_capacity(16),
                stopped: 0,
                shutdown_at: None,
            }
        }
    }

    impl Turns for Node {
        type Error = String;
        fn turn(&mut self, turn: Turn) -> Result<Flow, String> {
            self.seen.push(turn);
            if self.fail_at == Some(turn.index) {
                return Err(format!("failed at {}", turn.index));
            }
            if let Some((at, s)) = &self.shutdown_at
                && *at == turn.index
            {
                s.request();
            }
            Ok(if self.seen.len() as u64 == self.turns {
                Flow::End("completed")
            } else {
                Flow::Go
            })
        }
        fn stopped(&mut self) -> Result<(), String> {
            self.stopped += 1;
            Ok(())
        }
    }

    #[test]
    fn unpaced_turns_are_counted_from_zero_and_carry_no_pacer_figures() {
        let mut node = Node::new(4);
        let ended = drive(&mut node, None, &Shutdown::manual()).unwrap();
        assert_eq!(ended.how, "completed");
        let idx: Vec<u64> = node.seen.iter().map(|t| t.index).collect();
        assert_eq!(idx, [0, 1, 2, 3]);
        assert!(
            node.seen
                .iter()
                .all(|t| t.late_ns.is_none() && t.overruns.is_none())
        );
        assert!(node.seen.windows(2).all(|w| w[0].woke_ns <= w[1].woke_ns));
        assert_eq!(node.stopped, 0);
    }

    #[test]
    fn paced_turns_close_their_step_in_the_pacer() {
        let mut pacer = Pacer::new(PacerConfig::new(1_000_000, WaitStrategy::Sleep)).unwrap();
        let mut node = Node::new(3);
        drive(&mut node, Some(&mut pacer), &Shutdown::manual()).unwrap();
        assert_eq!(pacer.stats().steps, 3);
        // Every turn's step was closed, the last one (which ended the loop) too.
        assert_eq!(pacer.stats().step.count(), 3);
        assert!(node.seen.iter().all(|t| t.late_ns.is_some()));
    }

    #[test]
    fn a_signal_ends_the_loop_between_turns_with_the_nodes_last_words() {
        let shutdown = Shutdown::manual();
        let mut node = Node::new(100);
        node.shutdown_at = Some((1, shutdown.clone()));
        let ended = drive(&mut node, None, &shutdown).unwrap();
        assert_eq!(ended.how, "signal");
        // The turn that saw the signal came was finished; no turn began after it.
        assert_eq!(node.seen.len(), 2);
        assert_eq!(node.stopped, 1);
    }

    #[test]
    fn a_failing_turn_ends_the_loop_with_its_error() {
        let mut node = Node::new(100);
        node.fail_at = Some(2);
        let err = drive(&mut node, None, &Shutdown::manual()).unwrap_err();
        assert_eq!(err, "failed at 2");
        assert_eq!(node.stopped, 0);
    }
}
