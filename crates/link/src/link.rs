//! One end of the plant–controller exchange, whatever carries it: iceoryx2 shared memory (the
//! framework), or a UDP or Unix datagram socket (the baselines `hil bench` compares it with). The
//! loops are generic over [`Link`], so a benchmark swaps the transport and nothing else.
//!
//! The socket links send the bytes of the same `#[repr(C)]` messages: they copy them through the
//! kernel twice, which is exactly what the comparison is about. Across two hosts, where shared
//! memory stops, the Zenoh link (`zenoh_link`, the cargo feature `zenoh`) carries the same bytes
//! behind a small header.

use std::cell::Cell;
use std::fmt::Debug;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::prelude::{ZeroCopySend, ipc};
use thiserror::Error;

use crate::ipc::{Inbox, IpcError, Outbox};
use crate::messages::{RotorCommand, State};

#[derive(Debug, Error)]
pub enum LinkError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{what} on {endpoint}: {source}")]
    Socket {
        what: &'static str,
        endpoint: String,
        source: io::Error,
    },
    /// Zenoh refused to open the session or a port, or to send.
    #[error("zenoh: {what}: {detail}")]
    Zenoh { what: &'static str, detail: String },
    #[error(
        "--transport zenoh: this `hil` was built without Zenoh; build it with `cargo build \
         --release --features zenoh` (docs/two-hosts.md)"
    )]
    ZenohNotBuilt,
}

impl crate::ipc::ContractBreach for LinkError {
    fn breaks_contract(&self) -> bool {
        matches!(self, LinkError::Ipc(e) if crate::ipc::ContractBreach::breaks_contract(e))
    }
}

/// Which transport carries a run, and where.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Transport {
    /// iceoryx2 shared memory: the framework.
    #[default]
    Iceoryx2,
    /// UDP on 127.0.0.1: the plant binds `plant`, the controller `controller`.
    Udp {
        plant: SocketAddr,
        controller: SocketAddr,
    },
    /// Unix datagram sockets at these paths.
    Uds { plant: PathBuf, controller: PathBuf },
    /// Zenoh in peer mode, between two hosts (or two processes over loopback).
    Zenoh(ZenohEndpoints),
}

/// Where a Zenoh peer listens and what it connects to, e.g. `tcp/10.0.0.1:7447`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ZenohEndpoints {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// Multicast scouting (off unless asked: the peers are named).
    pub scouting: bool,
    /// Zenoh's low-latency unicast transport (no QoS lanes, no batching), for both peers.
    pub lowlatency: bool,
}

/// Where the plant listens and the controller connects when neither is told (one host).
pub const ZENOH_DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

impl ZenohEndpoints {
    /// The endpoints of `role` (`plant`, `controller`, `bridge`): as given, or, given none and no
    /// scouting, the plant's (and the bridge's) side listens on loopback and the controller
    /// connects to it.
    pub fn for_role(&self, role: &str) -> ZenohEndpoints {
        let mut e = self.clone();
        if e.listen.is_empty() && e.connect.is_empty() && !e.scouting {
            if role == "controller" {
                e.connect.push(ZENOH_DEFAULT_ENDPOINT.into());
            } else {
                e.listen.push(ZENOH_DEFAULT_ENDPOINT.into());
            }
        }
        e
    }
}

/// A Zenoh endpoint as the options take it: `tcp/HOST:PORT` or `udp/HOST:PORT`, the host a name,
/// an IPv4 address or a bracketed IPv6 one. Checked without Zenoh, so that every build refuses
/// the same bad values.
pub fn parse_zenoh_endpoint(s: &str) -> Result<String, String> {
    let bad = |why: &str| {
        Err(format!(
            "`{s}` is not a Zenoh endpoint ({why}; e.g. tcp/10.0.0.1:7447)"
        ))
    };
    let Some((proto, addr)) = s.split_once('/') else {
        return bad("no `tcp/` or `udp/`");
    };
    if proto != "tcp" && proto != "udp" {
        return bad("the protocol must be tcp or udp");
    }
    let Some((host, port)) = addr.rsplit_once(':') else {
        return bad("no `:PORT`");
    };
    if port.parse::<u16>().is_err() {
        return bad("the port must be 0 to 65535");
    }
    let host_ok = if let Some(inner) = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
        inner.parse::<std::net::Ipv6Addr>().is_ok()
    } else {
        !host.is_empty()
            && host.len() <= 253
            && host
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'.' || b == b'-')
    };
    if !host_ok {
        return bad("the host must be a name, an IPv4 address or [IPv6]");
    }
    Ok(s.to_owned())
}

impl Transport {
    pub fn name(&self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Udp { .. } => "udp",
            Transport::Uds { .. } => "uds",
            Transport::Zenoh(_) => "zenoh",
        }
    }
}

/// Sends `Out`, takes `In`. Every method is allocation-free after construction.
pub trait Link<Out, In> {
    fn send(&self, msg: Out) -> Result<(), LinkError>;
    /// Wakes a peer that sleeps on [`Link::wait`] (a no-op where the send itself wakes it).
    fn wake_peer(&self) -> Result<(), LinkError>;
    /// The oldest message not yet taken.
    fn receive(&self) -> Result<Option<In>, LinkError>;
    /// Sleeps until a message may be there or `timeout` passes.
    fn wait(&self, timeout: Duration) -> Result<bool, LinkError>;
    /// Whether a peer is there: iceoryx2 sees the peer's port; a socket link, once it has
    /// heard a datagram from the peer (it probes for one on each call until then). Never
    /// takes a message: whatever the peer sent is still there for [`Link::receive`].
    fn peer_present(&self) -> bool;
    /// `iceoryx2`, `udp`, `uds` or `zenoh`.
    fn transport(&self) -> &'static str;
    /// Frames the link itself refused before they became messages (a wrong header or size: a
    /// third process writing garbage on the key expression), since it opened. The loops count
    /// them with their rejected samples.
    fn refused(&self) -> u64 {
        0
    }
}

/// The messages as bytes on a socket. Both are `#[repr(C)]` with only 8-byte fields (two `u32`
/// side by side), so they have no padding and every bit pattern is a valid value.
pub trait Wire: Copy + Sized {
    fn as_bytes(&self) -> &[u8] {
        // Safety: Self is a padding-free repr(C) struct of plain numbers (see the trait doc).
        unsafe { std::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>()) }
    }
    /// The message in `bytes`, or `None` if the length is not the message's.
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != size_of::<Self>() {
            return None;
        }
        // Safety: the length matches and any bit pattern is a valid Self (see the trait doc).
        Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<Self>()) })
    }
}

impl Wire for State {}
impl Wire for RotorCommand {}
impl Wire for crate::signals::Signals {}

/// The framework's link: iceoryx2 publish-subscribe plus the paired events.
pub struct IpcLink<
    Out: Debug + ZeroCopySend + Copy + 'static,
    In: Debug + ZeroCopySend + Copy + 'static,
> {
    pub out: Outbox<Out>,
    pub inbox: Inbox<In>,
    // Dropped last: the ports use the node's shared state.
    _node: Node<ipc::Service>,
}

impl<Out, In> IpcLink<Out, In>
where
    Out: Debug + ZeroCopySend + Copy + 'static,
    In: Debug + ZeroCopySend + Copy + 'static,
{
    /// Opens the inbox first: once the peer sees our outbox, we already listen to it.
    pub fn open(
        node: Node<ipc::Service>,
        out: (&str, &str),
        inbox: (&str, &str),
    ) -> Result<Self, LinkError> {
        let inbox = Inbox::open(&node, inbox.0, inbox.1)?;
        let out = Outbox::open(&node, out.0, out.1)?;
        Ok(Self {
            out,
            inbox,
            _node: node,
        })
    }
}

impl<Out, In> Link<Out, In> for IpcLink<Out, In>
where
    Out: Debug + ZeroCopySend + Copy + 'static,
    In: Debug + ZeroCopySend + Copy + 'static,
{
    #[inline]
    fn send(&self, msg: Out) -> Result<(), LinkError> {
        Ok(self.out.send(msg)?)
    }
    #[inline]
    fn wake_peer(&self) -> Result<(), LinkError> {
        Ok(self.out.notify()?)
    }
    #[inline]
    fn receive(&self) -> Result<Option<In>, LinkError> {
        Ok(self.inbox.receive()?)
    }
    #[inline]
    fn wait(&self, timeout: Duration) -> Result<bool, LinkError> {
        Ok(self.inbox.wait(timeout)?)
    }
    /// A publisher on our inbox: the peer's outbox.
    fn peer_present(&self) -> bool {
        self.inbox.writers() > 0
    }
    fn transport(&self) -> &'static str {
        "iceoryx2"
    }
}

/// Sleeps in poll(2) until `fd` is readable or `timeout` has passed (in whole milliseconds, at
/// least one): whether it is readable; false after a signal too (the caller looks again).
pub(crate) fn poll_readable(fd: std::os::fd::RawFd, timeout: Duration) -> io::Result<bool> {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout.as_millis().clamp(1, i32::MAX as u128) as i32;
    // Safety: one valid pollfd for the duration of the call.
    let n = unsafe { libc::poll(&mut pfd, 1, ms) };
    if n < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::Interrupted {
            return Ok(false);
        }
        return Err(e);
    }
    Ok(n > 0)
}

/// A datagram socket of either kind.
enum Sock {
    /// Connected to the peer: it sends only there and receives only from there.
    Udp(UdpSocket),
    /// Sends to the peer's path (which may not exist yet).
    Uds(UnixDatagram, PathBuf),
}

/// A baseline link over a datagram socket, non-blocking, polled or slept on with poll(2).
pub struct SocketLink<Out: Wire, In: Wire> {
    sock: Sock,
    endpoint: String,
    /// Removed on drop (the socket file of a Unix datagram socket).
    path: Option<PathBuf>,
    /// A datagram from the peer has come: it is there (see [`SocketLink::peer_present`]).
    heard: Cell<bool>,
    _types: std::marker::PhantomData<(Out, In)>,
}

/// Largest datagram taken: a bigger one is not a message of ours (and is refused).
const MAX_DATAGRAM: usize = 512;

/// What a socket link sends while it looks for its peer: a length no message has, so the
/// peer's `receive()` skips it like any datagram that is not a message.
const PROBE: &[u8] = b"hil?";
const _: () = assert!(
    PROBE.len() != size_of::<State>()
        && PROBE.len() != size_of::<RotorCommand>()
        && PROBE.len() != size_of::<crate::signals::Signals>()
);

impl<Out: Wire, In: Wire> SocketLink<Out, In> {
    /// UDP on `local`, sending to and accepting only from `peer`.
    pub fn udp(local: SocketAddr, peer: SocketAddr) -> Result<Self, LinkError> {
        let endpoint = format!("udp {local} -> {peer}");
        let err = |what, source| LinkError::Socket {
            what,
            endpoint: endpoint.clone(),
            source,
        };
        let s = UdpSocket::bind(local).map_err(|e| err("bind", e))?;
        s.connect(peer).map_err(|e| err("connect", e))?;
        s.set_nonblocking(true)
            .map_err(|e| err("set_nonblocking", e))?;
        Ok(Self {
            sock: Sock::Udp(s),
            endpoint,
            path: None,
            heard: Cell::new(false),
            _types: std::marker::PhantomData,
        })
    }

    /// A Unix datagram socket at `local`, sending to `peer`.
    pub fn uds(local: PathBuf, peer: PathBuf) -> Result<Self, LinkError> {
        let endpoint = format!("uds {} -> {}", local.display(), peer.display());
        let err = |what, source| LinkError::Socket {
            what,
            endpoint: endpoint.clone(),
            source,
        };
        // A socket file left by a killed process of the same run would refuse the bind.
        let _ = std::fs::remove_file(&local);
        let s = UnixDatagram::bind(&local).map_err(|e| err("bind", e))?;
        s.set_nonblocking(true)
            .map_err(|e| err("set_nonblocking", e))?;
        Ok(Self {
            sock: Sock::Uds(s, peer),
            endpoint,
            path: Some(local),
            heard: Cell::new(false),
            _types: std::marker::PhantomData,
        })
    }

    fn fd(&self) -> i32 {
        match &self.sock {
            Sock::Udp(s) => s.as_raw_fd(),
            Sock::Uds(s, _) => s.as_raw_fd(),
        }
    }

    /// Whether a datagram waits in the socket, looked at without taking it (MSG_PEEK): the
    /// first may be the peer's first message, which must stay for `receive()`.
    fn datagram_waiting(&self) -> bool {
        let mut byte = 0u8;
        // Safety: a one-byte buffer that lives for the call; a longer datagram is truncated in
        // the copy only, and stays whole in the socket.
        let n = unsafe {
            libc::recv(
                self.fd(),
                (&raw mut byte).cast(),
                1,
                libc::MSG_PEEK | libc::MSG_DONTWAIT,
            )
        };
        // An error (no datagram, or the ICMP refusal of an earlier probe, which this read
        // clears) means nothing from the peer yet.
        n >= 0
    }

    #[cold]
    fn io(&self, what: &'static str, source: io::Error) -> LinkError {
        LinkError::Socket {
            what,
            endpoint: self.endpoint.clone(),
            source,
        }
    }
}

/// A send that found no peer yet: the message is lost, as a datagram to nobody is.
fn no_peer(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused | io::ErrorKind::NotFound | io::ErrorKind::WouldBlock
    )
}

impl<Out: Wire, In: Wire> Link<Out, In> for SocketLink<Out, In> {
    #[inline]
    fn send(&self, msg: Out) -> Result<(), LinkError> {
        let r = match &self.sock {
            Sock::Udp(s) => s.send(msg.as_bytes()),
            Sock::Uds(s, peer) => s.send_to(msg.as_bytes(), peer),
        };
        match r {
            Ok(_) => Ok(()),
            Err(e) if no_peer(&e) => Ok(()),
            Err(e) => Err(self.io("send", e)),
        }
    }

    #[inline]
    fn wake_peer(&self) -> Result<(), LinkError> {
        // The datagram itself wakes a peer in poll(2).
        Ok(())
    }

    #[inline]
    fn receive(&self) -> Result<Option<In>, LinkError> {
        let mut buf = [0u8; MAX_DATAGRAM];
        loop {
            let r = match &self.sock {
                Sock::Udp(s) => s.recv(&mut buf),
                Sock::Uds(s, _) => s.recv(&mut buf),
            };
            match r {
                // A datagram of the wrong length is not ours: skip it.
                Ok(n) => match In::from_bytes(&buf[..n]) {
                    Some(m) => return Ok(Some(m)),
                    None => continue,
                },
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                // An ICMP "port unreachable" for an earlier send: the peer is not there yet.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => return Ok(None),
                Err(e) => return Err(self.io("recv", e)),
            }
        }
    }

    #[inline]
    fn wait(&self, timeout: Duration) -> Result<bool, LinkError> {
        poll_readable(self.fd(), timeout).map_err(|e| self.io("poll", e))
    }

    /// Looks (without taking) for a datagram from the peer, then probes it: the peer, if it
    /// is there, hears us even if every earlier probe went out before its socket existed, so
    /// the side that hears first cannot leave the other waiting. A message found here stays in
    /// the socket for `receive()`; a probe found later is skipped there.
    fn peer_present(&self) -> bool {
        if self.heard.get() {
            return true;
        }
        let heard = self.datagram_waiting();
        self.heard.set(heard);
        // Lost if nobody is there yet, as any datagram to nobody.
        let _ = match &self.sock {
            Sock::Udp(s) => s.send(PROBE),
            Sock::Uds(s, peer) => s.send_to(PROBE, peer),
        };
        heard
    }

    fn transport(&self) -> &'static str {
        match self.sock {
            Sock::Udp(_) => "udp",
            Sock::Uds(..) => "uds",
        }
    }
}

impl<Out: Wire, In: Wire> Drop for SocketLink<Out, In> {
    fn drop(&mut self) {
        if let Some(p) = &self.path {
            let _ = std::fs::remove_file(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::state;

    #[test]
    fn messages_cross_a_socket_as_their_own_bytes() {
        let s = state(42);
        assert_eq!(State::from_bytes(s.as_bytes()), Some(s));
        assert_eq!(State::from_bytes(&s.as_bytes()[1..]), None);
    }

    #[test]
    fn a_udp_link_pair_delivers_in_order_and_ignores_foreign_datagrams() {
        let a: SocketAddr = "127.0.0.1:0".parse().unwrap();
        // Bind both with port 0 first to learn free ports, then connect them to each other.
        let pa = UdpSocket::bind(a).unwrap().local_addr().unwrap();
        let pb = UdpSocket::bind(a).unwrap().local_addr().unwrap();
        let plant: SocketLink<State, RotorCommand> = SocketLink::udp(pa, pb).unwrap();
        let ctl: SocketLink<RotorCommand, State> = SocketLink::udp(pb, pa).unwrap();
        assert_eq!(ctl.receive().unwrap(), None);
        for k in 0..5 {
            plant.send(state(k)).unwrap();
        }
        // A datagram from a third socket is not from the connected peer: the kernel drops it.
        UdpSocket::bind(a).unwrap().send_to(b"garbage", pb).unwrap();
        assert!(ctl.wait(Duration::from_millis(500)).unwrap());
        for k in 0..5 {
            assert_eq!(ctl.receive().unwrap().map(|s| s.seq), Some(k));
        }
        assert_eq!(ctl.receive().unwrap(), None);
    }

    /// Where the two ends of a socket link pair live, so a test can open them in any order.
    enum Ends {
        Udp(SocketAddr, SocketAddr),
        Uds(tempfile::TempDir),
    }

    impl Ends {
        fn udp() -> Self {
            let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
            let free = || UdpSocket::bind(any).unwrap().local_addr().unwrap();
            Ends::Udp(free(), free())
        }
        fn uds() -> Self {
            Ends::Uds(tempfile::tempdir().unwrap())
        }
        fn paths(d: &tempfile::TempDir) -> (PathBuf, PathBuf) {
            (d.path().join("plant.sock"), d.path().join("ctl.sock"))
        }
        fn plant(&self) -> SocketLink<State, RotorCommand> {
            match self {
                Ends::Udp(p, c) => SocketLink::udp(*p, *c).unwrap(),
                Ends::Uds(d) => {
                    let (p, c) = Self::paths(d);
                    SocketLink::uds(p, c).unwrap()
                }
            }
        }
        fn controller(&self) -> SocketLink<RotorCommand, State> {
            match self {
                Ends::Udp(p, c) => SocketLink::udp(*c, *p).unwrap(),
                Ends::Uds(d) => {
                    let (p, c) = Self::paths(d);
                    SocketLink::uds(c, p).unwrap()
                }
            }
        }
    }

    /// Up to a second for a peer to be seen: a datagram crosses in microseconds.
    fn soon(present: impl Fn() -> bool) -> bool {
        crate::test_support::soon(Duration::from_secs(1), present)
    }

    #[test]
    fn a_socket_link_sees_its_peer_only_once_it_has_heard_from_it_whoever_starts_first() {
        for ends in [Ends::udp(), Ends::uds()] {
            let ctl = ends.controller();
            // Alone: its probe goes nowhere, and nothing has come.
            assert!(!ctl.peer_present());
            assert!(!ctl.peer_present());
            let plant = ends.plant();
            // The controller's probes went out before the plant's socket existed.
            assert!(!plant.peer_present());
            // The plant's probe reached the controller, which answers with one of its own.
            assert!(soon(|| ctl.peer_present()));
            assert!(soon(|| plant.peer_present()));
            // Probes are not messages.
            assert_eq!(ctl.receive().unwrap(), None);
            assert_eq!(plant.receive().unwrap(), None);
        }
    }

    #[test]
    fn a_message_that_comes_while_a_socket_link_looks_for_its_peer_is_still_received() {
        for ends in [Ends::udp(), Ends::uds()] {
            let ctl = ends.controller();
            let plant = ends.plant();
            // The plant's first State is the first datagram the controller looks at.
            plant.send(state(0)).unwrap();
            assert!(soon(|| ctl.peer_present()));
            assert_eq!(ctl.receive().unwrap().map(|s| s.seq), Some(0));
            assert_eq!(ctl.receive().unwrap(), None);
        }
        for ends in [Ends::udp(), Ends::uds()] {
            let ctl = ends.controller();
            let plant = ends.plant();
            // A probe, then States, all waiting before the controller asks.
            assert!(!plant.peer_present());
            plant.send(state(1)).unwrap();
            plant.send(state(2)).unwrap();
            assert!(soon(|| ctl.peer_present()));
            assert!(ctl.wait(Duration::from_millis(500)).unwrap());
            assert_eq!(ctl.receive().unwrap().map(|s| s.seq), Some(1));
            assert_eq!(ctl.receive().unwrap().map(|s| s.seq), Some(2));
            assert_eq!(ctl.receive().unwrap(), None);
        }
    }

    #[test]
    fn a_uds_link_pair_delivers_and_removes_its_socket_files() {
        let dir = tempfile::tempdir().unwrap();
        let (pa, pb) = (dir.path().join("plant.sock"), dir.path().join("ctl.sock"));
        {
            let plant: SocketLink<State, RotorCommand> =
                SocketLink::uds(pa.clone(), pb.clone()).unwrap();
            // Sent before the peer exists: lost, not an error.
            plant.send(state(0)).unwrap();
            let ctl: SocketLink<RotorCommand, State> =
                SocketLink::uds(pb.clone(), pa.clone()).unwrap();
            plant.send(state(1)).unwrap();
            assert!(ctl.wait(Duration::from_millis(500)).unwrap());
            assert_eq!(ctl.receive().unwrap().map(|s| s.seq), Some(1));
            assert!(pa.exists() && pb.exists());
        }
        assert!(!pa.exists() && !pb.exists());
    }
}
