//! The peer as a node sees it: whether it is there yet, the stream of its samples (its
//! session, replays, gaps in its sequence numbers), and the frames its link refused.

use std::time::Duration;

use hil_link::link::Link;
use hil_link::messages::BadSample;
use hil_loop::clock::monotonic_ns;
use hil_loop::shutdown::Shutdown;
use hil_record::events::{EventSink, LoopEvent};

/// How the wait for a peer ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PeerWait {
    /// The peer is there.
    Present,
    /// A signal came first.
    Signal,
    /// Nobody came within the timeout; `waited_s` seconds were waited.
    TimedOut { waited_s: f64 },
}

/// Waits until a peer is on the other end of `link`, telling once what it waits for (`role`:
/// who waits; `peer`: for whom; `topic`: where the peer would publish).
pub fn wait_for_peer<Out, In>(
    link: &impl Link<Out, In>,
    shutdown: &Shutdown,
    timeout: Duration,
    role: &str,
    peer: &str,
    topic: &str,
) -> PeerWait {
    let start = monotonic_ns();
    let mut told = false;
    while !link.peer_present() {
        if shutdown.requested() {
            return PeerWait::Signal;
        }
        let waited_s = (monotonic_ns() - start) as f64 / 1e9;
        if waited_s > timeout.as_secs_f64() {
            return PeerWait::TimedOut { waited_s };
        }
        if !told {
            tracing::info!(
                "{role}: waiting for the {peer} on `{topic}` (up to {:.0} s)",
                timeout.as_secs_f64()
            );
            told = true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    PeerWait::Present
}

/// What a sample's sequence number says about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// Newer than any before it in its session (or the first of a session).
    New,
    /// Not newer than one already taken from its session: a replay, or a rogue publisher.
    Replayed,
}

/// What a node keeps of its peer's samples. Their sequence: a new session is a restarted peer,
/// a number that does not increase is a replay, a jump counts the samples lost in between.
/// Those it refused: broken ones (`rejected`: they fail the contract's checks) and stale ones
/// (well formed, but answering nothing awaited, replayed, or too old to act on), with the frames
/// its link refused before they became messages; each refusal is told as an event with its
/// running total. Allocation-free.
#[derive(Debug, Default, Clone)]
pub struct PeerBook {
    session: u64,
    last_seq: Option<u64>,
    dropped: u64,
    rejected: u64,
    stale: u64,
    /// The link's refused frames already told.
    frames_told: u64,
}

impl PeerBook {
    /// Takes note of sample `seq` of session `session`; a new session after the first raises
    /// `peer_restarted` naming `peer`. A replay moves nothing.
    #[inline]
    pub fn see(
        &mut self,
        session: u64,
        seq: u64,
        peer: &'static str,
        events: &mut EventSink,
    ) -> Seen {
        if session != self.session {
            if self.last_seq.is_some() {
                events.emit(LoopEvent::PeerRestarted { peer });
            }
            self.session = session;
        } else if let Some(last) = self.last_seq {
            if seq <= last {
                return Seen::Replayed;
            }
            self.dropped += seq - last - 1;
        }
        self.last_seq = Some(seq);
        Seen::New
    }

    /// Refuses a broken `what` for `why`. Returns false: what an admission answers for it.
    #[inline]
    pub fn refuse_broken(
        &mut self,
        what: &'static str,
        why: BadSample,
        events: &mut EventSink,
    ) -> bool {
        self.rejected += 1;
        events.emit(LoopEvent::Rejected {
            what,
            why,
            total: self.rejected,
        });
        false
    }

    /// Refuses a stale `what`. Returns false: what an admission answers for it.
    #[inline]
    pub fn refuse_stale(&mut self, what: &'static str, events: &mut EventSink) -> bool {
        self.stale += 1;
        events.emit(LoopEvent::Stale {
            what,
            total: self.stale,
        });
        false
    }

    /// Tells the frames `link` refused since the last look as one `rejected` event, whose total
    /// counts them with the samples refused as broken.
    #[inline]
    pub fn tell_frames<Out, In>(&mut self, link: &impl Link<Out, In>, events: &mut EventSink) {
        let refused = link.refused();
        if refused > self.frames_told {
            self.frames_told = refused;
            events.emit(LoopEvent::Rejected {
                what: "frame",
                why: BadSample::NotAFrame,
                total: self.rejected + refused,
            });
        }
    }

    /// Samples refused as broken, with the frames `link` refused.
    #[inline]
    pub fn rejected<Out, In>(&self, link: &impl Link<Out, In>) -> u64 {
        self.rejected + link.refused()
    }

    /// Samples refused as stale.
    #[inline]
    pub fn stale(&self) -> u64 {
        self.stale
    }

    /// Samples lost, found by gaps in the sequence numbers.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_record::events::spawn_logger;

    #[test]
    fn a_replay_is_refused_without_moving_the_sequence_and_a_gap_counts_the_lost() {
        let (mut events, logger) = spawn_logger("test", 64);
        let mut book = PeerBook::default();
        assert_eq!(book.see(7, 0, "plant", &mut events), Seen::New);
        assert_eq!(book.see(7, 3, "plant", &mut events), Seen::New);
        assert_eq!(book.see(7, 3, "plant", &mut events), Seen::Replayed);
        assert_eq!(book.see(7, 2, "plant", &mut events), Seen::Replayed);
        assert_eq!(book.see(7, 4, "plant", &mut events), Seen::New);
        assert_eq!(book.dropped(), 2);
        // A new session is a restarted peer: its numbers start afresh.
        assert_eq!(book.see(8, 0, "plant", &mut events), Seen::New);
        assert_eq!(book.dropped(), 2);
        drop(events);
        assert_eq!(logger.finish().get("peer_restarted"), Some(&1));
    }

    #[test]
    fn refusals_are_counted_apart_and_told_as_events() {
        let (mut events, logger) = spawn_logger("test", 64);
        let mut book = PeerBook::default();
        assert!(!book.refuse_broken("State", BadSample::NotFinite("x"), &mut events));
        assert!(!book.refuse_stale("State (too old)", &mut events));
        assert!(!book.refuse_stale("State", &mut events));
        assert_eq!(book.stale(), 2);
        drop(events);
        let told = logger.finish();
        assert_eq!(told.get("rejected"), Some(&1));
        assert_eq!(told.get("stale"), Some(&2));
    }
}
