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

/// The peer's samples by session and sequence number: a new session is a restarted peer, a
/// number that does not increase is a replay, a jump counts the samples lost in between.
/// Allocation-free.
#[derive(Debug, Default, Clone)]
pub struct PeerSequence {
    session: u64,
    last_seq: Option<u64>,
    dropped: u64,
}

impl PeerSequence {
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

    /// Samples lost, found by gaps in the sequence numbers.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The frames a link refused before they became messages, told as events as they grow.
#[derive(Debug, Default, Clone, Copy)]
pub struct RefusedFrames {
    told: u64,
}

impl RefusedFrames {
    /// Tells the frames `link` refused since the last look as one `rejected` event, whose total
    /// counts them with the node's own `rejected` samples.
    #[inline]
    pub fn tell<Out, In>(
        &mut self,
        link: &impl Link<Out, In>,
        rejected: u64,
        events: &mut EventSink,
    ) {
        let refused = link.refused();
        if refused > self.told {
            self.told = refused;
            events.emit(LoopEvent::Rejected {
                what: "frame",
                why: BadSample::NotAFrame,
                total: rejected + refused,
            });
        }
    }
}
