//! Byte links between the bridge and a real vehicle or an external simulator.
//!
//! Every link is a [`Wire`]: send bytes, wait a bounded time for bytes, and say what it is. A
//! new kind of link is one more `impl Wire`; the rest of the bridge only sees `Box<dyn Wire>`.
//! [`open`] builds a link from a URL:
//!
//! * `udp://HOST:PORT`: the peer listens at HOST:PORT. We bind `bind` (default loopback, port 0)
//!   and accept datagrams from that peer only.
//! * `udp-listen://HOST:PORT`: we bind HOST:PORT. The first sender becomes the peer; everyone
//!   else is refused and counted ([`Wire::foreign`]).
//! * `serial:///dev/ttyX?baud=921600`: a serial port, 8N1, no flow control, raw mode; `baud`
//!   defaults to [`DEFAULT_BAUD`].
//!
//! IPv6 hosts go in brackets (`udp://[::1]:14560`). Nothing binds a wildcard address unless the
//! URL or the `bind` argument says so, so a bridge never listens on the network by accident.
//!
//! ```no_run
//! use std::time::Duration;
//! use hil_bridge::wire;
//!
//! let mut link = wire::open("udp://127.0.0.1:14560", None)?;
//! eprintln!("talking over {}", link.describe());
//! link.send(b"hello")?;
//! let mut buf = [0u8; 2048];
//! match link.recv(&mut buf, Duration::from_millis(10))? {
//!     Some(n) => eprintln!("got {n} bytes"),
//!     None => eprintln!("nothing within 10 ms"),
//! }
//! # Ok::<(), wire::WireError>(())
//! ```

use std::io;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::os::fd::{AsRawFd, RawFd};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One byte link. Implementations own their file descriptor; dropping the link closes it.
pub trait Wire: Send {
    /// Sends one datagram (UDP) or writes all the bytes (serial). A UDP peer that is not there
    /// yet is not an error: the datagram is lost, as it would be on a real network.
    fn send(&mut self, bytes: &[u8]) -> Result<(), WireError>;
    /// Waits up to `timeout` for data. `Ok(Some(n))`: `n` bytes are in `buf` (one datagram for
    /// UDP, whatever has arrived for serial); `Ok(None)`: nothing arrived in time. The timeout
    /// is rounded up to whole milliseconds; a zero timeout is a non-blocking check.
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Option<usize>, WireError>;
    /// `udp`, `udp-listen` or `serial`.
    fn kind(&self) -> &'static str;
    /// True for a byte stream (serial): frames may arrive split or merged.
    fn is_stream(&self) -> bool;
    /// Datagrams refused because they came from another address than the peer's.
    fn foreign(&self) -> u64;
    /// A human-readable endpoint description for logs (`udp 127.0.0.1:40123 -> 127.0.0.1:14560`).
    fn describe(&self) -> String;
    /// When the kernel received the datagram the last `recv` returned (CLOCK_REALTIME, ns), on
    /// links that ask the kernel for it ([`open_to_host`]); `None` elsewhere.
    fn arrival_realtime_ns(&self) -> Option<u64> {
        None
    }
}

/// Why a link could not be opened or used. Every message names the link.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    /// The URL is malformed, names an unknown scheme or carries a bad option.
    #[error("link URL `{url}`: {reason}")]
    Url { url: String, reason: String },
    /// A socket or file-descriptor operation failed.
    #[error("{endpoint}: {what}: {source}")]
    Io {
        /// The link, as [`Wire::describe`] (or the URL before the link exists) puts it.
        endpoint: String,
        /// What we were doing, e.g. `cannot bind`.
        what: &'static str,
        source: io::Error,
    },
    /// The serial port could not be opened or configured.
    #[error("serial link {path}: cannot open: {source}")]
    Serial {
        path: String,
        source: serialport::Error,
    },
    /// A datagram did not fit the receive buffer. It has been consumed: its tail is gone, and
    /// passing the head on would hand a decoder a frame that only looks plausible. The endpoint
    /// is shared, not formatted: anyone can send an oversized datagram, and that must not make
    /// the receive loop allocate.
    #[error(
        "{endpoint}: dropped a {len}-byte datagram that does not fit the {capacity}-byte buffer"
    )]
    Truncated {
        endpoint: Arc<str>,
        len: usize,
        capacity: usize,
    },
}

/// Serial baud rate when the URL does not say (the usual PX4/ArduPilot companion-link rate).
pub const DEFAULT_BAUD: u32 = 921_600;

/// How long a serial `send` may wait for the kernel to take all the bytes. The port has no flow
/// control, so the only reason to wait is a full output queue; past this the far side is not
/// draining (a stuck pty, an unplugged adapter) and blocking the bridge would hide it.
const SERIAL_WRITE_TIMEOUT: Duration = Duration::from_secs(1);

const SCHEMES: &str =
    "expected udp://HOST:PORT, udp-listen://HOST:PORT or serial:///dev/PATH?baud=N";

/// Opens the link named by `url`. `bind` is the local address of a `udp://` link (default
/// `127.0.0.1:0`, or `[::1]:0` for an IPv6 peer); it is refused for the other schemes, whose
/// URL already says where they live.
impl WireError {
    /// Whether the user gave something wrong (a bad URL or option), rather than the link
    /// failing: the command line turns it into exit code 2.
    pub fn is_input(&self) -> bool {
        matches!(self, WireError::Url { .. })
    }
}

pub fn open(url: &str, bind: Option<SocketAddr>) -> Result<Box<dyn Wire>, WireError> {
    let bad = |reason: String| WireError::Url {
        url: url.to_owned(),
        reason,
    };
    if url.is_empty() {
        return Err(bad(format!("empty; {SCHEMES}")));
    }
    let Some((scheme, rest)) = url.split_once("://") else {
        return Err(bad(format!("no `://`; {SCHEMES}")));
    };
    let scheme = scheme.to_ascii_lowercase();
    if bind.is_some() && scheme != "udp" {
        return Err(bad(format!(
            "a bind address only applies to udp:// links; a {scheme}:// link says where it \
             lives in its URL"
        )));
    }
    match scheme.as_str() {
        "udp" => Ok(Box::new(Udp::open(url, rest, bind)?)),
        "udp-listen" => Ok(Box::new(UdpListen::open(url, rest)?)),
        "serial" => Ok(Box::new(Serial::open(url, rest)?)),
        _ => Err(bad(format!("unknown scheme `{scheme}`; {SCHEMES}"))),
    }
}

/// The peer address of a `udp://HOST:PORT` URL (any other scheme is refused), for links that
/// are not one socket to one peer (Betaflight's SITL: [`open_to_host`]).
pub fn udp_peer(url: &str) -> Result<SocketAddr, WireError> {
    let Some(rest) = url
        .split_once("://")
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("udp"))
        .map(|(_, rest)| rest)
    else {
        return Err(WireError::Url {
            url: url.to_owned(),
            reason: "expected udp://HOST:PORT".to_owned(),
        });
    };
    let peer = resolve(url, rest, None)?;
    if peer.port() == 0 {
        return Err(WireError::Url {
            url: url.to_owned(),
            reason: "port 0 is not a peer's port".to_owned(),
        });
    }
    Ok(peer)
}

// ---------------------------------------------------------------------------------------------
// URL pieces

/// Splits `HOST:PORT` (or `[V6]:PORT`) and resolves it. `prefer` picks the address family when
/// the host has several; without it IPv4 wins because our defaults are IPv4 loopback.
fn resolve(url: &str, hostport: &str, prefer: Option<SocketAddr>) -> Result<SocketAddr, WireError> {
    let bad = |reason: String| WireError::Url {
        url: url.to_owned(),
        reason,
    };
    if hostport.is_empty() {
        return Err(bad("missing HOST:PORT".to_owned()));
    }
    let (host, port) = if let Some(bracketed) = hostport.strip_prefix('[') {
        let Some((host, after)) = bracketed.split_once(']') else {
            return Err(bad("`[` without a closing `]`".to_owned()));
        };
        let Some(port) = after.strip_prefix(':') else {
            return Err(bad(format!("expected `:PORT` after `[{host}]`")));
        };
        (host, port)
    } else {
        let Some((host, port)) = hostport.rsplit_once(':') else {
            return Err(bad(format!("missing `:PORT` after `{hostport}`")));
        };
        if host.contains(':') {
            return Err(bad(
                "IPv6 addresses need brackets, e.g. `udp://[::1]:14560`".to_owned(),
            ));
        }
        (host, port)
    };
    if host.is_empty() {
        return Err(bad(
            "missing host (use 127.0.0.1 to stay on this machine)".to_owned()
        ));
    }
    let port: u16 = port
        .parse()
        .map_err(|_| bad(format!("port `{port}` is not a number in 0..=65535")))?;
    let addrs: Vec<SocketAddr> = if let Ok(ip) = host.parse::<IpAddr>() {
        vec![SocketAddr::new(ip, port)]
    } else if hostport.starts_with('[') {
        return Err(bad(format!("`{host}` is not an IPv6 address")));
    } else {
        (host, port)
            .to_socket_addrs()
            .map_err(|source| WireError::Io {
                endpoint: url.to_owned(),
                what: "cannot resolve the host",
                source,
            })?
            .collect()
    };
    let family_of = |want: SocketAddr| {
        addrs
            .iter()
            .copied()
            .find(|a| a.is_ipv4() == want.is_ipv4())
    };
    let chosen = match prefer {
        Some(want) => family_of(want),
        None => addrs
            .iter()
            .copied()
            .find(SocketAddr::is_ipv4)
            .or(addrs.first().copied()),
    };
    chosen.ok_or_else(|| match prefer {
        Some(want) => bad(format!(
            "`{host}` has no address of the same IP family as {want}"
        )),
        None => bad(format!("`{host}` resolves to no address")),
    })
}

// ---------------------------------------------------------------------------------------------
// Waiting with poll(2)

/// When a `recv` or `send` must give up. `None` means the timeout is too long for `Instant`
/// (`Duration::MAX`, say): wait in the longest chunks poll(2) takes, which is forever in practice.
#[derive(Clone, Copy)]
struct Deadline(Option<Instant>);

impl Deadline {
    fn after(timeout: Duration) -> Self {
        Self(Instant::now().checked_add(timeout))
    }

    /// Milliseconds left, rounded up so that poll never gives up before the deadline.
    fn poll_ms(self) -> libc::c_int {
        let Some(at) = self.0 else {
            return libc::c_int::MAX;
        };
        let ms = at
            .saturating_duration_since(Instant::now())
            .as_nanos()
            .div_ceil(1_000_000);
        libc::c_int::try_from(ms).unwrap_or(libc::c_int::MAX)
    }

    fn passed(self) -> bool {
        self.0.is_some_and(|at| Instant::now() >= at)
    }
}

/// Waits until `fd` reports one of `events` (or an error/hang-up condition) or the deadline
/// passes. Returns the reported events, 0 on timeout.
fn wait_fd(fd: RawFd, events: libc::c_short, deadline: Deadline) -> io::Result<libc::c_short> {
    loop {
        let mut pfd = libc::pollfd {
            fd,
            events,
            revents: 0,
        };
        // SAFETY: `pfd` is one valid, writable pollfd and we pass a count of 1.
        let ready = unsafe { libc::poll(&mut pfd, 1, deadline.poll_ms()) };
        if ready >= 0 {
            return Ok(if ready == 0 { 0 } else { pfd.revents });
        }
        let err = io::Error::last_os_error();
        // A signal is not the caller's timeout: wait for what is left of it.
        if err.kind() != io::ErrorKind::Interrupted {
            return Err(err);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// UDP

/// Receives one datagram with its source. Unlike `UdpSocket::recv_from` this reports the
/// datagram's full length (MSG_TRUNC) so a too-small buffer is an error instead of a silently
/// cut frame. The socket is non-blocking; callers poll first.
fn recv_datagram(sock: &UdpSocket, buf: &mut [u8]) -> io::Result<(usize, Option<SocketAddr>)> {
    // SAFETY: sockaddr_storage is plain old data; all-zero is a valid (AF_UNSPEC) value.
    let mut from: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    let mut from_len = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    // SAFETY: `buf` is valid for `buf.len()` writable bytes, `from` for `from_len` bytes, and
    // the kernel writes no more than those lengths.
    let n = unsafe {
        libc::recvfrom(
            sock.as_raw_fd(),
            buf.as_mut_ptr().cast(),
            buf.len(),
            libc::MSG_TRUNC,
            (&raw mut from).cast(),
            &mut from_len,
        )
    };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    Ok((n as usize, sockaddr_to_std(&from)))
}

fn sockaddr_to_std(storage: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match libc::c_int::from(storage.ss_family) {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in, and sockaddr_storage is
            // large and aligned enough for every sockaddr type.
            let sin =
                unsafe { &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            let ip = Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr));
            Some(SocketAddr::new(IpAddr::V4(ip), u16::from_be(sin.sin_port)))
        }
        libc::AF_INET6 => {
            // SAFETY: as above, for sockaddr_in6.
            let sin6 = unsafe {
                &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>()
            };
            let ip = Ipv6Addr::from(sin6.sin6_addr.s6_addr);
            Some(SocketAddr::V6(std::net::SocketAddrV6::new(
                ip,
                u16::from_be(sin6.sin6_port),
                sin6.sin6_flowinfo,
                sin6.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

/// The receive loop both UDP links share: poll, take one datagram, let `accept` judge its
/// source. Refused datagrams are counted and the wait goes on until the deadline, so a chatty
/// stranger cannot make `recv` return early with nothing, nor late: once the deadline has
/// passed, a refused datagram ends the wait even if more are queued behind it.
fn recv_from_peer(
    sock: &UdpSocket,
    endpoint: &Arc<str>,
    buf: &mut [u8],
    timeout: Duration,
    foreign: &mut u64,
    accept: impl FnMut(SocketAddr) -> bool,
) -> Result<Option<usize>, WireError> {
    recv_from_peer_with(sock, endpoint, buf, timeout, foreign, accept, recv_datagram)
}

/// [`recv_from_peer`] with the receiving call given (one that also reads a time stamp).
fn recv_from_peer_with(
    sock: &UdpSocket,
    endpoint: &Arc<str>,
    buf: &mut [u8],
    timeout: Duration,
    foreign: &mut u64,
    mut accept: impl FnMut(SocketAddr) -> bool,
    mut recv: impl FnMut(&UdpSocket, &mut [u8]) -> io::Result<(usize, Option<SocketAddr>)>,
) -> Result<Option<usize>, WireError> {
    let io_err = |what, source| WireError::Io {
        endpoint: endpoint.to_string(),
        what,
        source,
    };
    let deadline = Deadline::after(timeout);
    loop {
        let ready = wait_fd(sock.as_raw_fd(), libc::POLLIN, deadline)
            .map_err(|e| io_err("cannot wait for data", e))?;
        if ready == 0 {
            return Ok(None);
        }
        match recv(sock, buf) {
            Ok((len, from)) => {
                if !from.is_some_and(&mut accept) {
                    *foreign += 1;
                    // A stranger keeping the socket busy would otherwise hold the caller here
                    // (poll never times out while data is queued): no command sent, no state
                    // timeout noticed, for as long as the flood lasts.
                    if deadline.passed() {
                        return Ok(None);
                    }
                    continue;
                }
                if len > buf.len() {
                    return Err(WireError::Truncated {
                        endpoint: Arc::clone(endpoint),
                        len,
                        capacity: buf.len(),
                    });
                }
                return Ok(Some(len));
            }
            // An ICMP "port unreachable" for an earlier send surfaces here on a connected
            // socket (poll reports POLLERR, recv returns the error once and clears it). The
            // peer simply is not up yet; that means nothing was received, not a broken link.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Err(io_err("cannot receive", e)),
        }
    }
}

/// Whether a datagram from `from` is from `peer`. Only address and port count: the kernel fills
/// in an IPv6 scope id and flow label that a peer parsed from a URL does not have.
fn same_endpoint(from: SocketAddr, peer: SocketAddr) -> bool {
    from.ip() == peer.ip() && from.port() == peer.port()
}

/// Whether a failed UDP send only means "this datagram is lost", which UDP allows.
fn send_is_lost_datagram(e: &io::Error) -> bool {
    // WouldBlock: the socket buffer is full, the same as a congested link dropping the packet;
    // waiting would stall the real-time loop for a datagram that is stale by then anyway.
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused | io::ErrorKind::WouldBlock
    )
}

/// `udp://HOST:PORT`: a connected socket talking to one known peer.
struct Udp {
    sock: UdpSocket,
    local: SocketAddr,
    peer: SocketAddr,
    /// `udp LOCAL -> PEER`, for errors.
    name: Arc<str>,
    foreign: u64,
}

impl Udp {
    fn open(url: &str, hostport: &str, bind: Option<SocketAddr>) -> Result<Self, WireError> {
        let peer = resolve(url, hostport, bind)?;
        if peer.port() == 0 {
            return Err(WireError::Url {
                url: url.to_owned(),
                reason: "port 0 is not a peer's port".to_owned(),
            });
        }
        let bind = match bind {
            Some(bind) => bind,
            // A loopback-bound socket cannot route to another machine (connect fails with
            // EINVAL), and silently widening the default to 0.0.0.0 is what we promise not to do.
            None if !peer.ip().is_loopback() => {
                return Err(WireError::Url {
                    url: url.to_owned(),
                    reason: format!(
                        "peer {peer} is not a loopback address, and the default bind address \
                         (loopback) cannot reach it; pass a bind address (this machine's address \
                         on that network, or 0.0.0.0:0 to let the kernel choose)"
                    ),
                });
            }
            None if peer.is_ipv4() => SocketAddr::new(Ipv4Addr::LOCALHOST.into(), 0),
            None => SocketAddr::new(Ipv6Addr::LOCALHOST.into(), 0),
        };
        let endpoint = format!("udp {bind} -> {peer}");
        let io_err = |what, source| WireError::Io {
            endpoint: endpoint.clone(),
            what,
            source,
        };
        let sock = UdpSocket::bind(bind).map_err(|e| io_err("cannot bind", e))?;
        // connect() makes the kernel drop datagrams from anyone else. Datagrams that arrived
        // between bind and connect are still queued, which is why recv checks the source too.
        sock.connect(peer)
            .map_err(|e| io_err("cannot connect to the peer", e))?;
        sock.set_nonblocking(true)
            .map_err(|e| io_err("cannot make the socket non-blocking", e))?;
        let local = sock
            .local_addr()
            .map_err(|e| io_err("cannot read the bound address", e))?;
        Ok(Self {
            sock,
            local,
            peer,
            name: format!("udp {local} -> {peer}").into(),
            foreign: 0,
        })
    }
}

impl Wire for Udp {
    fn send(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        let first = match self.sock.send(bytes) {
            Ok(_) => return Ok(()),
            Err(e) => e,
        };
        // A pending ICMP error from an earlier datagram fails this send without sending it;
        // reporting the error cleared it, so one retry gets this datagram out if the peer has
        // come up since.
        let result = if first.kind() == io::ErrorKind::ConnectionRefused {
            self.sock.send(bytes).map(drop)
        } else {
            Err(first)
        };
        match result {
            Err(e) if !send_is_lost_datagram(&e) => Err(WireError::Io {
                endpoint: self.describe(),
                what: "cannot send",
                source: e,
            }),
            _ => Ok(()),
        }
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Option<usize>, WireError> {
        let peer = self.peer;
        recv_from_peer(
            &self.sock,
            &self.name,
            buf,
            timeout,
            &mut self.foreign,
            |from| same_endpoint(from, peer),
        )
    }

    fn kind(&self) -> &'static str {
        "udp"
    }

    fn is_stream(&self) -> bool {
        false
    }

    fn foreign(&self) -> u64 {
        self.foreign
    }

    fn describe(&self) -> String {
        format!("udp {} -> {}", self.local, self.peer)
    }
}

/// `udp-listen://HOST:PORT`: a bound socket whose first sender becomes the peer. It stays
/// unconnected so that strangers' datagrams reach us and can be counted rather than vanish.
struct UdpListen {
    sock: UdpSocket,
    local: SocketAddr,
    peer: Option<SocketAddr>,
    /// `udp-listen LOCAL`, for errors.
    name: Arc<str>,
    foreign: u64,
}

impl UdpListen {
    fn open(url: &str, hostport: &str) -> Result<Self, WireError> {
        let bind = resolve(url, hostport, None)?;
        let io_err = |what, source| WireError::Io {
            endpoint: format!("udp-listen {bind}"),
            what,
            source,
        };
        let sock = UdpSocket::bind(bind).map_err(|e| io_err("cannot bind", e))?;
        sock.set_nonblocking(true)
            .map_err(|e| io_err("cannot make the socket non-blocking", e))?;
        let local = sock
            .local_addr()
            .map_err(|e| io_err("cannot read the bound address", e))?;
        Ok(Self {
            sock,
            local,
            peer: None,
            name: format!("udp-listen {local}").into(),
            foreign: 0,
        })
    }
}

impl Wire for UdpListen {
    fn send(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        // Nobody has spoken yet, so there is nowhere to send: the datagram is lost, as it would
        // be if the peer were down.
        let Some(peer) = self.peer else { return Ok(()) };
        match self.sock.send_to(bytes, peer) {
            Err(e) if !send_is_lost_datagram(&e) => Err(WireError::Io {
                endpoint: self.describe(),
                what: "cannot send",
                source: e,
            }),
            _ => Ok(()),
        }
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Option<usize>, WireError> {
        let peer = &mut self.peer;
        recv_from_peer(
            &self.sock,
            &self.name,
            buf,
            timeout,
            &mut self.foreign,
            |from| same_endpoint(from, *peer.get_or_insert(from)),
        )
    }

    fn kind(&self) -> &'static str {
        "udp-listen"
    }

    fn is_stream(&self) -> bool {
        false
    }

    fn foreign(&self) -> u64 {
        self.foreign
    }

    fn describe(&self) -> String {
        match self.peer {
            Some(peer) => format!("udp-listen {} <- {peer}", self.local),
            None => format!("udp-listen {} (no peer yet)", self.local),
        }
    }
}

/// A UDP socket bound at `bind` that sends to `to` and takes datagrams from `to`'s host, from
/// any port: a peer that listens on one port and answers from another one of its own, as
/// Betaflight's SITL does (it takes states on 9003 and sends its motors from an unbound
/// socket). Datagrams from any other host are refused and counted.
pub fn open_to_host(bind: SocketAddr, to: SocketAddr) -> Result<Box<dyn Wire>, WireError> {
    if to.port() == 0 {
        return Err(WireError::Url {
            url: to.to_string(),
            reason: "port 0 is not a peer's port".to_owned(),
        });
    }
    let endpoint = format!("udp {bind} -> {to}");
    let io_err = |what, source| WireError::Io {
        endpoint: endpoint.clone(),
        what,
        source,
    };
    let sock = UdpSocket::bind(bind).map_err(|e| io_err("cannot bind", e))?;
    sock.set_nonblocking(true)
        .map_err(|e| io_err("cannot make the socket non-blocking", e))?;
    let one: libc::c_int = 1;
    // SAFETY: setsockopt on our socket with a c_int option value of its size.
    let ok = unsafe {
        libc::setsockopt(
            sock.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            (&raw const one).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    } == 0;
    if !ok {
        return Err(io_err(
            "cannot ask for receive time stamps",
            io::Error::last_os_error(),
        ));
    }
    let local = sock
        .local_addr()
        .map_err(|e| io_err("cannot read the bound address", e))?;
    Ok(Box::new(UdpToHost {
        sock,
        local,
        to,
        name: format!("udp {local} -> {to}").into(),
        foreign: 0,
        arrival: None,
    }))
}

struct UdpToHost {
    sock: UdpSocket,
    local: SocketAddr,
    to: SocketAddr,
    name: Arc<str>,
    foreign: u64,
    arrival: Option<u64>,
}

/// [`recv_datagram`] by recvmsg(2), with the kernel's receive time stamp (SO_TIMESTAMPNS,
/// CLOCK_REALTIME) put in `arrival`.
fn recv_datagram_stamped(
    sock: &UdpSocket,
    buf: &mut [u8],
    arrival: &mut Option<u64>,
) -> io::Result<(usize, Option<SocketAddr>)> {
    // SAFETY: plain old data; all-zero is a valid value of each.
    let mut from: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    // u64s: aligned for the cmsghdr the kernel writes there.
    let mut control = [0u64; 8];
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // SAFETY: as above.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = (&raw mut from).cast();
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &raw mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: every pointer in `msg` is valid for the length given with it, for this call.
    let n = unsafe { libc::recvmsg(sock.as_raw_fd(), &raw mut msg, libc::MSG_TRUNC) };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    *arrival = None;
    // SAFETY: the CMSG_* macros walk the control buffer the kernel filled, within
    // `msg_controllen`; a SCM_TIMESTAMPNS message carries one timespec.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&raw const msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                *arrival = Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64);
            }
            c = libc::CMSG_NXTHDR(&raw const msg, c);
        }
    }
    Ok((n as usize, sockaddr_to_std(&from)))
}

/// CLOCK_REALTIME now (ns), the clock of the kernel's receive time stamps.
pub fn realtime_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &raw mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Wire for UdpToHost {
    fn send(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        match self.sock.send_to(bytes, self.to) {
            Err(e) if !send_is_lost_datagram(&e) => Err(WireError::Io {
                endpoint: self.describe(),
                what: "cannot send",
                source: e,
            }),
            _ => Ok(()),
        }
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Option<usize>, WireError> {
        let host = self.to.ip();
        let arrival = &mut self.arrival;
        recv_from_peer_with(
            &self.sock,
            &self.name,
            buf,
            timeout,
            &mut self.foreign,
            |from| from.ip() == host,
            |sock, buf| recv_datagram_stamped(sock, buf, arrival),
        )
    }

    fn arrival_realtime_ns(&self) -> Option<u64> {
        self.arrival
    }

    fn kind(&self) -> &'static str {
        "udp"
    }

    fn is_stream(&self) -> bool {
        false
    }

    fn foreign(&self) -> u64 {
        self.foreign
    }

    fn describe(&self) -> String {
        format!(
            "udp {} -> {} (answers from any port of {})",
            self.local,
            self.to,
            self.to.ip()
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Serial

/// `serial:///dev/ttyX?baud=N`: a tty in raw 8N1 mode without flow control. serialport opens
/// and configures it (and takes TIOCEXCL plus an flock, so a second bridge cannot share the
/// port); the I/O is our own poll + read/write on its fd so the timeouts behave like UDP's.
struct Serial {
    port: serialport::TTYPort,
    path: String,
    baud: u32,
}

impl Serial {
    fn open(url: &str, rest: &str) -> Result<Self, WireError> {
        let bad = |reason: String| WireError::Url {
            url: url.to_owned(),
            reason,
        };
        let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
        if path.is_empty() {
            return Err(bad(
                "missing device path, e.g. serial:///dev/ttyUSB0".to_owned()
            ));
        }
        if !path.starts_with('/') {
            return Err(bad(format!(
                "device path `{path}` is not absolute (write three slashes: serial:///dev/...)"
            )));
        }
        let mut baud = None;
        for pair in query.split('&').filter(|p| !p.is_empty()) {
            let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
            match key {
                "baud" if baud.is_some() => return Err(bad("key `baud` given twice".to_owned())),
                "baud" => match value.parse::<u32>() {
                    Ok(b) if b > 0 => baud = Some(b),
                    _ => {
                        return Err(bad(format!(
                            "key `baud`: `{value}` is not a positive whole number"
                        )));
                    }
                },
                _ => return Err(bad(format!("unknown key `{key}` (known: baud)"))),
            }
        }
        let baud = baud.unwrap_or(DEFAULT_BAUD);
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .open_native()
            .map_err(|source| WireError::Serial {
                path: path.to_owned(),
                source,
            })?;
        let wire = Self {
            port,
            path: path.to_owned(),
            baud,
        };
        // serialport leaves the fd blocking. Non-blocking lets a write that meets a full output
        // queue return instead of hanging past SERIAL_WRITE_TIMEOUT, and makes a read after a
        // spurious wake-up harmless.
        let fd = wire.port.as_raw_fd();
        // SAFETY: fcntl on an fd we own, with F_GETFL/F_SETFL and an int flag argument.
        let ok = unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFL);
            flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) >= 0
        };
        if !ok {
            return Err(wire.io_err(
                "cannot make the port non-blocking",
                io::Error::last_os_error(),
            ));
        }
        Ok(wire)
    }

    fn io_err(&self, what: &'static str, source: io::Error) -> WireError {
        WireError::Io {
            endpoint: self.describe(),
            what,
            source,
        }
    }
}

impl Wire for Serial {
    fn send(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        let fd = self.port.as_raw_fd();
        let deadline = Deadline::after(SERIAL_WRITE_TIMEOUT);
        let mut rest = bytes;
        while !rest.is_empty() {
            // SAFETY: `rest` is valid for `rest.len()` readable bytes.
            let n = unsafe { libc::write(fd, rest.as_ptr().cast(), rest.len()) };
            if n > 0 {
                rest = &rest[n as usize..];
                continue;
            }
            let err = if n == 0 {
                io::Error::from(io::ErrorKind::WriteZero)
            } else {
                io::Error::last_os_error()
            };
            match err.kind() {
                io::ErrorKind::Interrupted => {}
                io::ErrorKind::WouldBlock => {
                    let ready = wait_fd(fd, libc::POLLOUT, deadline)
                        .map_err(|e| self.io_err("cannot wait to write", e))?;
                    if ready == 0 {
                        let msg = format!(
                            "only {} of {} bytes written in {SERIAL_WRITE_TIMEOUT:?}",
                            bytes.len() - rest.len(),
                            bytes.len()
                        );
                        let timed_out = io::Error::new(io::ErrorKind::TimedOut, msg);
                        return Err(self.io_err("the port is not draining", timed_out));
                    }
                }
                _ => return Err(self.io_err("cannot write", err)),
            }
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Option<usize>, WireError> {
        let fd = self.port.as_raw_fd();
        let deadline = Deadline::after(timeout);
        loop {
            let ready = wait_fd(fd, libc::POLLIN, deadline)
                .map_err(|e| self.io_err("cannot wait for data", e))?;
            if ready == 0 {
                return Ok(None);
            }
            if buf.is_empty() {
                return Ok(Some(0));
            }
            // SAFETY: `buf` is valid for `buf.len()` writable bytes.
            let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n > 0 {
                return Ok(Some(n as usize));
            }
            if n == 0 {
                // poll said readable yet there is nothing: the device hung up (adapter unplugged,
                // pty master closed). Returning Some(0) would have the caller spin on it.
                let gone = io::Error::new(io::ErrorKind::UnexpectedEof, "the device hung up");
                return Err(self.io_err("cannot read", gone));
            }
            let err = io::Error::last_os_error();
            if !matches!(
                err.kind(),
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
            ) {
                return Err(self.io_err("cannot read", err));
            }
        }
    }

    fn kind(&self) -> &'static str {
        "serial"
    }

    fn is_stream(&self) -> bool {
        true
    }

    fn foreign(&self) -> u64 {
        0
    }

    fn describe(&self) -> String {
        format!("serial {} {} 8N1", self.path, self.baud)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::{FromRawFd, OwnedFd};

    const SHORT: Duration = Duration::from_millis(50);
    const LONG: Duration = Duration::from_secs(2);

    /// A port that was free a moment ago. Binding port 0 and dropping the socket races with
    /// other processes in theory; on a test machine's loopback that does not happen.
    fn free_port() -> u16 {
        UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }

    fn recv_text(wire: &mut dyn Wire, timeout: Duration) -> Option<String> {
        let mut buf = [0u8; 1500];
        let n = wire.recv(&mut buf, timeout).unwrap()?;
        Some(String::from_utf8_lossy(&buf[..n]).into_owned())
    }

    /// A `udp-listen` link on a free port and a `udp` link that already has talked to it, so the
    /// listener knows its peer.
    fn linked_pair() -> (Box<dyn Wire>, Box<dyn Wire>, SocketAddr) {
        let addr = SocketAddr::from(([127, 0, 0, 1], free_port()));
        let mut listen = open(&format!("udp-listen://{addr}"), None).unwrap();
        let mut udp = open(&format!("udp://{addr}"), None).unwrap();
        udp.send(b"hello").unwrap();
        assert_eq!(recv_text(listen.as_mut(), LONG).as_deref(), Some("hello"));
        (listen, udp, addr)
    }

    #[test]
    fn a_udp_link_and_a_udp_listen_link_talk_both_ways_on_loopback() {
        let (mut listen, mut udp, addr) = linked_pair();
        listen.send(b"welcome").unwrap();
        assert_eq!(recv_text(udp.as_mut(), LONG).as_deref(), Some("welcome"));
        for i in 0..10 {
            udp.send(format!("ping {i}").as_bytes()).unwrap();
            assert_eq!(recv_text(listen.as_mut(), LONG), Some(format!("ping {i}")));
            listen.send(format!("pong {i}").as_bytes()).unwrap();
            assert_eq!(recv_text(udp.as_mut(), LONG), Some(format!("pong {i}")));
        }
        assert_eq!((udp.kind(), listen.kind()), ("udp", "udp-listen"));
        assert!(!udp.is_stream() && !listen.is_stream());
        assert_eq!((udp.foreign(), listen.foreign()), (0, 0));
        let described = udp.describe();
        assert!(described.starts_with("udp 127.0.0.1:"), "{described}");
        assert!(described.ends_with(&format!(" -> {addr}")), "{described}");
        assert!(
            listen
                .describe()
                .starts_with(&format!("udp-listen {addr} <- 127.0.0.1:"))
        );
    }

    #[test]
    fn the_udp_listen_link_answers_the_first_peer_only() {
        let (mut listen, mut udp, addr) = linked_pair();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        stranger.send_to(b"intruder 1", addr).unwrap();
        stranger.send_to(b"intruder 2", addr).unwrap();
        udp.send(b"from the peer").unwrap();
        // The strangers' datagrams are queued first; recv skips them and returns the peer's.
        assert_eq!(
            recv_text(listen.as_mut(), LONG).as_deref(),
            Some("from the peer")
        );
        assert_eq!(listen.foreign(), 2);
        assert_eq!(recv_text(listen.as_mut(), SHORT), None);
        // Replies still go to the first peer, not to whoever spoke last.
        listen.send(b"reply").unwrap();
        assert_eq!(recv_text(udp.as_mut(), LONG).as_deref(), Some("reply"));
        stranger.set_read_timeout(Some(SHORT)).unwrap();
        assert!(
            stranger.recv_from(&mut [0u8; 64]).is_err(),
            "the stranger got a reply"
        );
    }

    #[test]
    fn strangers_queued_ahead_cannot_keep_recv_past_its_deadline() {
        let (mut listen, mut udp, addr) = linked_pair();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        for _ in 0..50 {
            stranger.send_to(b"stranger", addr).unwrap();
        }
        udp.send(b"from the peer").unwrap();
        std::thread::sleep(SHORT);
        // Past its (zero) deadline, recv gives up at the first stranger: a flood that keeps the
        // queue full must not hold the caller's loop inside recv.
        assert_eq!(recv_text(listen.as_mut(), Duration::ZERO), None);
        assert_eq!(listen.foreign(), 1);
        // Within its deadline it skips them all to the peer's datagram.
        assert_eq!(
            recv_text(listen.as_mut(), LONG).as_deref(),
            Some("from the peer")
        );
        assert_eq!(listen.foreign(), 50);
    }

    #[test]
    fn the_udp_link_drops_datagrams_from_a_third_socket() {
        let (_listen, mut udp, _) = linked_pair();
        let udp_addr: SocketAddr = udp.describe().split(' ').nth(1).unwrap().parse().unwrap();
        let third = UdpSocket::bind("127.0.0.1:0").unwrap();
        third.send_to(b"not the peer", udp_addr).unwrap();
        // The connected socket's kernel filter drops it; nothing ever arrives.
        assert_eq!(recv_text(udp.as_mut(), SHORT), None);
        assert_eq!(udp.foreign(), 0);
    }

    #[test]
    fn recv_returns_none_when_nothing_was_sent() {
        let addr = SocketAddr::from(([127, 0, 0, 1], free_port()));
        let mut listen = open(&format!("udp-listen://{addr}"), None).unwrap();
        let mut udp = open(&format!("udp://{addr}"), None).unwrap();
        let mut buf = [0u8; 64];
        assert!(listen.recv(&mut buf, SHORT).unwrap().is_none());
        assert!(udp.recv(&mut buf, SHORT).unwrap().is_none());
        // A zero timeout is a non-blocking check, not "wait forever".
        assert!(listen.recv(&mut buf, Duration::ZERO).unwrap().is_none());
        assert!(udp.recv(&mut buf, Duration::ZERO).unwrap().is_none());
    }

    #[test]
    fn a_zero_timeout_still_returns_a_datagram_that_is_already_there() {
        let (mut listen, mut udp, _) = linked_pair();
        listen.send(b"queued").unwrap();
        let mut buf = [0u8; 64];
        let deadline = Instant::now() + LONG;
        // Loopback delivery is synchronous in practice; the loop only guards against a slow CI.
        let got = loop {
            if let Some(n) = udp.recv(&mut buf, Duration::ZERO).unwrap() {
                break n;
            }
            assert!(Instant::now() < deadline, "the datagram never arrived");
        };
        assert_eq!(&buf[..got], b"queued");
    }

    #[test]
    fn a_udp_link_whose_peer_is_not_there_yet_neither_fails_nor_loses_later_datagrams() {
        let addr = SocketAddr::from(([127, 0, 0, 1], free_port()));
        let mut udp = open(&format!("udp://{addr}"), None).unwrap();
        // Nobody listens: each send earns an ICMP port-unreachable, which Linux turns into a
        // pending ECONNREFUSED on the connected socket.
        udp.send(b"too early").unwrap();
        assert_eq!(recv_text(udp.as_mut(), SHORT), None);
        udp.send(b"still too early").unwrap();
        // Let the ICMP arrive so an error is pending (loopback is quick; this is slack).
        std::thread::sleep(SHORT);
        // The peer comes up; the pending error must not eat the next datagram (Linux fails
        // that send with ECONNREFUSED and does not transmit it).
        let mut listen = open(&format!("udp-listen://{addr}"), None).unwrap();
        udp.send(b"on time").unwrap();
        assert_eq!(recv_text(listen.as_mut(), LONG).as_deref(), Some("on time"));
    }

    #[test]
    fn a_udp_listen_link_drops_sends_before_it_knows_a_peer() {
        let mut listen = open("udp-listen://127.0.0.1:0", None).unwrap();
        listen.send(b"to nobody").unwrap();
        assert!(
            listen.describe().ends_with("(no peer yet)"),
            "{}",
            listen.describe()
        );
    }

    #[test]
    fn a_datagram_larger_than_the_buffer_is_an_error_not_a_cut_frame() {
        let (mut listen, mut udp, _) = linked_pair();
        udp.send(&[7u8; 100]).unwrap();
        let mut small = [0u8; 10];
        let err = listen.recv(&mut small, LONG).unwrap_err();
        assert!(
            matches!(
                err,
                WireError::Truncated {
                    len: 100,
                    capacity: 10,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("udp-listen 127.0.0.1:"), "{err}");
        // The link carries on with the next datagram.
        udp.send(b"next").unwrap();
        assert_eq!(recv_text(listen.as_mut(), LONG).as_deref(), Some("next"));
    }

    #[test]
    fn an_ipv6_peer_gets_an_ipv6_loopback_bind() {
        let Ok(listen) = open("udp-listen://[::1]:0", None) else {
            return; // no IPv6 loopback in this sandbox
        };
        let port = listen
            .describe()
            .split(' ')
            .nth(1)
            .unwrap()
            .parse::<SocketAddr>()
            .unwrap();
        let udp = open(&format!("udp://{port}"), None).unwrap();
        assert!(
            udp.describe().starts_with("udp [::1]:"),
            "{}",
            udp.describe()
        );
    }

    fn url_error(url: &str, bind: Option<SocketAddr>) -> String {
        match open(url, bind) {
            Ok(wire) => panic!("`{url}` opened as {}", wire.describe()),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn url_errors_name_the_url_and_the_bad_part() {
        let err = url_error("tcp://127.0.0.1:5760", None);
        assert!(
            err.contains("`tcp://127.0.0.1:5760`") && err.contains("udp-listen://"),
            "{err}"
        );
        let err = url_error("serial:///dev/ttyUSB0?baud=fast", None);
        assert!(err.contains("`baud`") && err.contains("fast"), "{err}");
        let err = url_error("serial:///dev/ttyUSB0?baud=0", None);
        assert!(err.contains("`baud`"), "{err}");
        let err = url_error("serial:///dev/ttyUSB0?baud=9600&parity=even", None);
        assert!(
            err.contains("`parity`") && err.contains("serial:///dev/ttyUSB0"),
            "{err}"
        );
        let err = url_error("udp-listen://:14560", None);
        assert!(err.contains("missing host"), "{err}");
        let err = url_error("udp://127.0.0.1:99999", None);
        assert!(err.contains("`99999`"), "{err}");
        let err = url_error("udp://192.0.2.1:14560", None);
        assert!(err.contains("bind address"), "{err}");
        let bind = Some(SocketAddr::from(([127, 0, 0, 1], 0)));
        let err = url_error("udp-listen://127.0.0.1:0", bind);
        assert!(err.contains("bind address only applies"), "{err}");
    }

    #[test]
    fn odd_urls_are_errors_and_never_panics() {
        let odd = [
            "",
            "udp",
            "udp:",
            "udp://",
            "udp://host",
            "udp://127.0.0.1",
            "udp://127.0.0.1:",
            "udp://127.0.0.1:0",
            "udp://:14560",
            "udp://[::1]:x",
            "udp://[::1]",
            "udp://[::1",
            "udp://[nonsense]:1",
            "udp://::1:14560",
            "udp://127.0.0.1:65536",
            "udp://127.0.0.1:-1",
            "udp://127.0.0.1:184467440737095516160000",
            "udp://127.0.0.1:14560/path",
            "udp-listen://",
            "udp-listen://[]:1",
            "serial://",
            "serial:///",
            "serial://dev/ttyUSB0",
            "serial:///dev/ttyUSB0?",
            "serial:///dev/ttyUSB0?baud",
            "serial:///dev/ttyUSB0?baud=",
            "serial:///dev/ttyUSB0?baud=99999999999999",
            "serial:///dev/ttyUSB0?baud=9600&baud=9600",
            "serial:///dev/ttyUSB0?=",
            "serial:///nonexistent/tty?baud=9600",
            "://",
            "ÿ://é:1",
        ];
        for url in odd {
            match open(url, None) {
                Ok(wire) => panic!("`{url}` opened as {}", wire.describe()),
                Err(e @ WireError::Url { .. }) => {
                    assert!(e.to_string().contains(&format!("`{url}`")), "{e}");
                }
                // Well-formed but unusable: the device or host does not exist.
                Err(e) => assert!(!e.to_string().is_empty(), "{url}"),
            }
        }
        // The serial open failure names the device, not just "No such file".
        let err = url_error("serial:///nonexistent/tty?baud=9600", None);
        assert!(err.contains("/nonexistent/tty"), "{err}");
    }

    /// A pseudo-terminal pair: the master plays the vehicle, the slave path is the "port".
    struct Pty {
        master: OwnedFd,
        slave_path: String,
        _slave: OwnedFd,
    }

    fn pty() -> Pty {
        let (mut master, mut slave) = (-1, -1);
        // SAFETY: two valid out-pointers; the name/termios/winsize arguments may be null.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            )
        };
        assert_eq!(rc, 0, "openpty: {}", io::Error::last_os_error());
        // SAFETY: openpty succeeded, so both fds are open and now ours alone.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        // Raw mode on our side too, so the line discipline neither echoes nor maps CR/LF.
        // SAFETY: tcgetattr fills the termios struct before we read it.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            assert_eq!(libc::tcgetattr(master.as_raw_fd(), &mut t), 0);
            libc::cfmakeraw(&mut t);
            assert_eq!(libc::tcsetattr(master.as_raw_fd(), libc::TCSANOW, &t), 0);
        }
        let link = format!("/proc/self/fd/{}", slave.as_raw_fd());
        let slave_path = std::fs::read_link(link)
            .unwrap()
            .to_string_lossy()
            .into_owned();
        Pty {
            master,
            slave_path,
            _slave: slave,
        }
    }

    fn write_master(pty: &Pty, bytes: &[u8]) {
        // SAFETY: `bytes` is valid for its length. A pty takes a few KiB at once; tests stay
        // far below that, so one write is all of it.
        let n = unsafe { libc::write(pty.master.as_raw_fd(), bytes.as_ptr().cast(), bytes.len()) };
        assert_eq!(n, bytes.len() as isize, "{}", io::Error::last_os_error());
    }

    fn read_master(pty: &Pty, want: usize) -> Vec<u8> {
        let fd = pty.master.as_raw_fd();
        let deadline = Deadline::after(LONG);
        let mut got = Vec::new();
        while got.len() < want {
            assert!(
                wait_fd(fd, libc::POLLIN, deadline).unwrap() != 0,
                "only {got:?} arrived"
            );
            let mut chunk = [0u8; 512];
            // SAFETY: `chunk` is valid for its length.
            let n = unsafe { libc::read(fd, chunk.as_mut_ptr().cast(), chunk.len()) };
            assert!(n > 0, "{}", io::Error::last_os_error());
            got.extend_from_slice(&chunk[..n as usize]);
        }
        got
    }

    /// Every byte value, so that CR, LF, ^C, XON/XOFF and DEL would show any tty translation.
    fn message() -> Vec<u8> {
        (0..300u32).map(|i| (i * 7 % 256) as u8).collect()
    }

    #[test]
    fn a_serial_link_over_a_pseudo_terminal_carries_bytes_both_ways() {
        let pty = pty();
        let mut wire = open(&format!("serial://{}?baud=921600", pty.slave_path), None).unwrap();
        assert_eq!(wire.kind(), "serial");
        assert!(wire.is_stream());
        assert_eq!(
            wire.describe(),
            format!("serial {} 921600 8N1", pty.slave_path)
        );
        let mut buf = [0u8; 64];
        assert_eq!(wire.recv(&mut buf, SHORT).unwrap(), None);
        assert_eq!(wire.recv(&mut buf, Duration::ZERO).unwrap(), None);

        write_master(&pty, b"\r\nvehicle\x03\x11\x13\x7f\n");
        let n = wire.recv(&mut buf, LONG).unwrap().unwrap();
        assert_eq!(&buf[..n], b"\r\nvehicle\x03\x11\x13\x7f\n");

        wire.send(b"bridge\r\n\x00\xff").unwrap();
        assert_eq!(read_master(&pty, 10), b"bridge\r\n\x00\xff");
    }

    #[test]
    fn a_300_byte_message_written_in_pieces_arrives_completely_over_serial() {
        let pty = pty();
        let mut wire = open(&format!("serial://{}", pty.slave_path), None).unwrap();
        assert!(wire.describe().contains(&DEFAULT_BAUD.to_string()));
        let msg = message();
        let writer = {
            let msg = msg.clone();
            let fd = pty.master.try_clone().unwrap();
            std::thread::spawn(move || {
                for piece in msg.chunks(37) {
                    // SAFETY: `piece` is valid for its length.
                    let n =
                        unsafe { libc::write(fd.as_raw_fd(), piece.as_ptr().cast(), piece.len()) };
                    assert_eq!(n, piece.len() as isize);
                    std::thread::sleep(Duration::from_millis(3));
                }
            })
        };
        let mut got = Vec::new();
        let mut calls = 0;
        let mut buf = [0u8; 128];
        while got.len() < msg.len() {
            let n = wire
                .recv(&mut buf, LONG)
                .unwrap()
                .expect("the rest never arrived");
            got.extend_from_slice(&buf[..n]);
            calls += 1;
        }
        writer.join().unwrap();
        assert_eq!(got, msg);
        assert!(
            calls > 1,
            "a stream delivers what has arrived, not whole messages"
        );

        // And the other way: one send, read back however the tty splits it.
        wire.send(&msg).unwrap();
        assert_eq!(read_master(&pty, msg.len()), msg);
    }

    #[test]
    fn a_serial_port_cannot_be_opened_twice() {
        let pty = pty();
        let url = format!("serial://{}", pty.slave_path);
        let _first = open(&url, None).unwrap();
        let err = url_error(&url, None);
        assert!(err.contains(&pty.slave_path), "{err}");
    }

    #[test]
    fn a_serial_link_reports_a_hang_up_instead_of_returning_nothing_forever() {
        let pty = pty();
        let mut wire = open(&format!("serial://{}", pty.slave_path), None).unwrap();
        drop(pty);
        let err = wire.recv(&mut [0u8; 16], LONG).unwrap_err();
        assert!(err.to_string().starts_with("serial /dev/pts/"), "{err}");
    }
}
