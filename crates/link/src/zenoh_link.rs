//! The link between two hosts: Zenoh in peer mode (`--transport zenoh`, the cargo feature
//! `zenoh`), where shared memory stops at the host's edge.
//!
//! Each side publishes its message on `hil/<run-id>/state` or `hil/<run-id>/rotor_cmd` and
//! subscribes to the other's. A frame is a 12-byte header (magic `HILZ`, the contract version,
//! the payload's size, little-endian `u32`s) and the bytes of the `#[repr(C)]` message; a frame
//! whose header or size is not this build's is refused and counted ([`Link::refused`]), never
//! read.
//!
//! Zenoh delivers samples on its own threads (a callback); the callback checks the frame and
//! pushes the message into a preallocated wait-free ring (`rtrb`) and wakes an `eventfd`, so that
//! the loop takes messages without a lock or an allocation of its own and sleeps with poll(2)
//! as on the socket links. Zenoh itself allocates per message (the payload it copies from our
//! slice, its own buffers): see docs/two-hosts.md.
//!
//! The peer is there when our publisher matches a subscriber (Zenoh's matching status), as an
//! iceoryx2 publisher on the inbox is there for the shared-memory link.
//!
//! ```no_run
//! use hil_link::link::{Link, ZenohEndpoints};
//! use hil_link::messages::{RotorCommand, State};
//! use hil_link::zenoh_link::ZenohLink;
//!
//! let ends = ZenohEndpoints { listen: vec!["tcp/0.0.0.0:7447".into()], ..Default::default() };
//! let plant: ZenohLink<State, RotorCommand> =
//!     ZenohLink::open(&ends, "hil/demo/state", "hil/demo/rotor_cmd", false).unwrap();
//! while !plant.peer_present() {
//!     std::thread::sleep(std::time::Duration::from_millis(2));
//! }
//! ```

use std::cell::RefCell;
use std::io;
use std::marker::PhantomData;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use zenoh::Wait;
use zenoh::matching::MatchingListener;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};

use crate::contract::CONTRACT_VERSION;
use crate::link::{Link, LinkError, Wire, ZenohEndpoints, poll_readable};

/// `HILZ`: a frame of ours.
pub const MAGIC: u32 = u32::from_le_bytes(*b"HILZ");
/// Magic, contract version, payload size.
pub const HEADER_LEN: usize = 12;
/// The largest frame built here (the State's 176 bytes and the header fit).
const MAX_FRAME: usize = 256;
/// Messages the ring holds for the loop: far more than one control period brings.
const RING: usize = 256;

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadFrame {
    /// Shorter than the header, or not our magic.
    NotOurs,
    /// Our magic, another contract version.
    Version(u32),
    /// The size the header or the frame says is not this message's.
    Size(usize),
}

/// `msg` as a frame in `buf`; the frame's length.
pub fn encode<M: Wire>(msg: &M, buf: &mut [u8; MAX_FRAME]) -> usize {
    let body = msg.as_bytes();
    buf[0..4].copy_from_slice(&MAGIC.to_le_bytes());
    buf[4..8].copy_from_slice(&CONTRACT_VERSION.to_le_bytes());
    buf[8..12].copy_from_slice(&(body.len() as u32).to_le_bytes());
    buf[HEADER_LEN..HEADER_LEN + body.len()].copy_from_slice(body);
    HEADER_LEN + body.len()
}

/// The message in `frame`, or why it is not one.
pub fn decode<M: Wire>(frame: &[u8]) -> Result<M, BadFrame> {
    let word = |i: usize| u32::from_le_bytes(frame[i..i + 4].try_into().unwrap());
    if frame.len() < HEADER_LEN || word(0) != MAGIC {
        return Err(BadFrame::NotOurs);
    }
    let version = word(4);
    if version != CONTRACT_VERSION {
        return Err(BadFrame::Version(version));
    }
    let size = word(8) as usize;
    let body = &frame[HEADER_LEN..];
    if size != size_of::<M>() || body.len() != size {
        return Err(BadFrame::Size(size.max(body.len())));
    }
    M::from_bytes(body).ok_or(BadFrame::Size(body.len()))
}

/// What Zenoh's callback thread shares with the link.
struct Shared {
    refused: AtomicU64,
    /// Messages the full ring could not take (the loop fell behind by [`RING`] messages).
    overflowed: AtomicU64,
    matching: AtomicBool,
    /// Written once per message pushed: the loop sleeps on it.
    wake: OwnedFd,
}

impl Shared {
    fn wake(&self) {
        let one: u64 = 1;
        // Safety: an 8-byte write from a live u64 to our eventfd. A full counter (never, at
        // 2^64 - 1) or an interrupted write only costs a wake-up the ring makes up for.
        unsafe { libc::write(self.wake.as_raw_fd(), (&raw const one).cast(), 8) };
    }
}

/// One side of the rig over Zenoh: sends `Out` on one key expression, takes `In` from another.
pub struct ZenohLink<Out: Wire, In: Wire + Send + 'static> {
    publisher: Publisher<'static>,
    ring: RefCell<rtrb::Consumer<In>>,
    shared: Arc<Shared>,
    // Kept for their callbacks; dropped before the session is closed.
    _subscriber: Subscriber<()>,
    _matching: MatchingListener<()>,
    session: zenoh::Session,
    _out: PhantomData<Out>,
}

fn zerr(what: &'static str) -> impl FnOnce(zenoh::Error) -> LinkError {
    move |e| LinkError::Zenoh {
        what,
        detail: e.to_string(),
    }
}

/// The Zenoh configuration of these endpoints: peer mode, only the named endpoints, scouting
/// off unless asked, reconnection tried every 0.2 to 1 s (a restarted peer is found again
/// quickly).
pub fn config(ends: &ZenohEndpoints) -> Result<zenoh::Config, LinkError> {
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialize");
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: &str| {
        c.insert_json5(key, value).map_err(|e| LinkError::Zenoh {
            what: "configuration",
            detail: format!("{key} = {value}: {e}"),
        })
    };
    set("mode", "\"peer\"")?;
    set("listen/endpoints", &json(&ends.listen))?;
    set("connect/endpoints", &json(&ends.connect))?;
    set(
        "connect/retry",
        "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2}",
    )?;
    let scouting = if ends.scouting { "true" } else { "false" };
    set("scouting/multicast/enabled", scouting)?;
    set("scouting/gossip/enabled", scouting)?;
    if ends.lowlatency {
        // The low-latency transport has no QoS lanes: both keys go together.
        set("transport/unicast/lowlatency", "true")?;
        set("transport/unicast/qos/enabled", "false")?;
    }
    Ok(c)
}

impl<Out: Wire, In: Wire + Send + 'static> ZenohLink<Out, In> {
    /// Opens a peer session on `ends`, subscribes to `inbox` first (once the peer matches our
    /// publisher, we already listen to it), then declares the publisher on `out`. `lossless`
    /// (lockstep): a message that cannot leave at once is waited for, not dropped; lockstep has
    /// one message in flight, and a dropped one would stall the rig until the peer's timeout.
    pub fn open(
        ends: &ZenohEndpoints,
        out: &str,
        inbox: &str,
        lossless: bool,
    ) -> Result<Self, LinkError> {
        // Safety: eventfd takes no pointers; a valid descriptor is owned from here on.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(LinkError::Socket {
                what: "eventfd",
                endpoint: inbox.into(),
                source: io::Error::last_os_error(),
            });
        }
        // Safety: `fd` is a fresh descriptor that nothing else owns.
        let wake = unsafe { OwnedFd::from_raw_fd(fd) };
        let shared = Arc::new(Shared {
            refused: AtomicU64::new(0),
            overflowed: AtomicU64::new(0),
            matching: AtomicBool::new(false),
            wake,
        });
        let session = zenoh::open(config(ends)?)
            .wait()
            .map_err(zerr("opening the session"))?;
        let (producer, consumer) = rtrb::RingBuffer::<In>::new(RING);
        // Zenoh may call from more than one of its threads: the producer is theirs to share.
        let producer = Mutex::new(producer);
        let cb = Arc::clone(&shared);
        let subscriber = session
            .declare_subscriber(inbox.to_owned())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                match decode::<In>(&bytes) {
                    Ok(msg) => {
                        let pushed = producer
                            .lock()
                            .map(|mut p| p.push(msg).is_ok())
                            .unwrap_or(false);
                        if !pushed {
                            cb.overflowed.fetch_add(1, Ordering::Relaxed);
                        }
                        cb.wake();
                    }
                    Err(_) => {
                        cb.refused.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
            .wait()
            .map_err(zerr("declaring the subscriber"))?;
        let publisher = session
            .declare_publisher(out.to_owned())
            // Free and triggered: a message that cannot leave at once is dropped, not waited
            // for (the next one is newer, and a loop never blocks on a link that is down).
            // Lockstep: every one must arrive (seen here: one State in a few thousand dropped
            // under load, and the plant waited for its answer until its timeout).
            .congestion_control(if lossless {
                CongestionControl::Block
            } else {
                CongestionControl::Drop
            })
            .priority(Priority::RealTime)
            // Sent at once, not batched with the next.
            .express(true)
            .wait()
            .map_err(zerr("declaring the publisher"))?;
        let m = Arc::clone(&shared);
        let matching = publisher
            .matching_listener()
            .callback(move |status| m.matching.store(status.matching(), Ordering::Release))
            .wait()
            .map_err(zerr("declaring the matching listener"))?;
        // A peer already there may have matched before the listener was declared.
        if let Ok(status) = publisher.matching_status().wait()
            && status.matching()
        {
            shared.matching.store(true, Ordering::Release);
        }
        Ok(Self {
            publisher,
            ring: RefCell::new(consumer),
            shared,
            _subscriber: subscriber,
            _matching: matching,
            session,
            _out: PhantomData,
        })
    }

    /// Messages lost because the loop let the ring fill up.
    pub fn overflowed(&self) -> u64 {
        self.shared.overflowed.load(Ordering::Relaxed)
    }

    /// Empties the eventfd's counter (non-blocking: nothing to read is fine).
    fn drain_wake(&self) {
        let mut n: u64 = 0;
        // Safety: an 8-byte read into a live u64 from our non-blocking eventfd.
        unsafe {
            libc::read(
                self.shared.wake.as_raw_fd(),
                (&raw mut n).cast(),
                size_of::<u64>(),
            )
        };
    }
}

impl<Out: Wire, In: Wire + Send + 'static> Link<Out, In> for ZenohLink<Out, In> {
    #[inline]
    fn send(&self, msg: Out) -> Result<(), LinkError> {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&msg, &mut buf);
        // Zenoh copies the payload into a buffer of its own (an allocation per message, and
        // more inside): counted as the middleware's, as iceoryx2's are.
        hil_loop::alloc_count::in_ipc(|| self.publisher.put(&buf[..n]).wait())
            .map_err(zerr("publishing"))
    }

    #[inline]
    fn wake_peer(&self) -> Result<(), LinkError> {
        // The sample itself wakes the peer (its callback writes its eventfd).
        Ok(())
    }

    #[inline]
    fn receive(&self) -> Result<Option<In>, LinkError> {
        Ok(self.ring.borrow_mut().pop().ok())
    }

    #[inline]
    fn wait(&self, timeout: Duration) -> Result<bool, LinkError> {
        if !self.ring.borrow().is_empty() {
            return Ok(true);
        }
        let woken = poll_readable(self.shared.wake.as_raw_fd(), timeout).map_err(|e| {
            LinkError::Socket {
                what: "poll",
                endpoint: "zenoh eventfd".into(),
                source: e,
            }
        })?;
        // A push after this read writes the eventfd again: no wake-up is lost.
        self.drain_wake();
        Ok(woken || !self.ring.borrow().is_empty())
    }

    fn peer_present(&self) -> bool {
        self.shared.matching.load(Ordering::Acquire)
    }

    fn transport(&self) -> &'static str {
        "zenoh"
    }

    fn refused(&self) -> u64 {
        self.shared.refused.load(Ordering::Relaxed)
    }
}

impl<Out: Wire, In: Wire + Send + 'static> Drop for ZenohLink<Out, In> {
    fn drop(&mut self) {
        // Closed now, so that the peer sees us leave at once rather than at the lease's end.
        let _ = self.session.close().wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{RotorCommand, State};
    use crate::test_support::state;

    #[test]
    fn a_frame_carries_the_message_s_own_bytes_behind_the_header() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&state(5), &mut buf);
        assert_eq!(n, HEADER_LEN + size_of::<State>());
        assert_eq!(&buf[..4], b"HILZ");
        assert_eq!(decode::<State>(&buf[..n]), Ok(state(5)));
    }

    #[test]
    fn a_frame_of_another_kind_version_or_size_is_refused() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&state(5), &mut buf);
        assert_eq!(decode::<State>(b"garbage"), Err(BadFrame::NotOurs));
        assert_eq!(decode::<State>(&[]), Err(BadFrame::NotOurs));
        let mut other = buf;
        other[4..8].copy_from_slice(&2u32.to_le_bytes());
        assert_eq!(decode::<State>(&other[..n]), Err(BadFrame::Version(2)));
        // A State where a RotorCommand is awaited, and a frame cut short.
        assert!(matches!(
            decode::<RotorCommand>(&buf[..n]),
            Err(BadFrame::Size(_))
        ));
        assert!(matches!(
            decode::<State>(&buf[..n - 1]),
            Err(BadFrame::Size(_))
        ));
    }

    /// Two endpoints on loopback, a port the OS had free a moment ago; and that endpoint.
    fn pair() -> (
        ZenohLink<State, RotorCommand>,
        ZenohLink<RotorCommand, State>,
        String,
    ) {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let at = format!("tcp/127.0.0.1:{port}");
        let plant = ZenohLink::open(
            &ZenohEndpoints {
                listen: vec![at.clone()],
                ..Default::default()
            },
            "hil/zt/state",
            "hil/zt/rotor_cmd",
            true,
        )
        .unwrap();
        let ctl = ZenohLink::open(
            &ZenohEndpoints {
                connect: vec![at.clone()],
                ..Default::default()
            },
            "hil/zt/rotor_cmd",
            "hil/zt/state",
            true,
        )
        .unwrap();
        (plant, ctl, at)
    }

    /// Up to 10 s for Zenoh's peers to meet and deliver.
    fn soon(done: impl FnMut() -> bool) -> bool {
        crate::test_support::soon(Duration::from_secs(10), done)
    }

    #[test]
    fn two_zenoh_peers_find_each_other_deliver_in_order_and_refuse_a_third_s_garbage() {
        let (plant, ctl, at) = pair();
        assert!(soon(|| plant.peer_present() && ctl.peer_present()));
        // A third process's publisher on the plant's inbox (it connects to the plant, which
        // listens), writing what is not a frame.
        let rogue = zenoh::open(
            config(&ZenohEndpoints {
                connect: vec![at],
                ..Default::default()
            })
            .unwrap(),
        )
        .wait()
        .unwrap();
        let rp = rogue.declare_publisher("hil/zt/rotor_cmd").wait().unwrap();
        assert!(soon(|| rp.matching_status().wait().unwrap().matching()));
        rp.put(&b"garbage"[..]).wait().unwrap();
        for k in 0..5 {
            plant.send(state(k)).unwrap();
        }
        let mut got = Vec::new();
        assert!(soon(|| {
            ctl.wait(Duration::from_millis(5)).unwrap();
            while let Some(s) = ctl.receive().unwrap() {
                got.push(s.seq);
            }
            got.len() == 5 && plant.refused() == 1
        }));
        assert_eq!(got, [0, 1, 2, 3, 4]);
        assert_eq!(plant.receive().unwrap(), None, "garbage is never a message");
        assert_eq!((plant.refused(), ctl.refused()), (1, 0));
        assert_eq!(ctl.overflowed(), 0);
    }
}
