//! The live view: a Foxglove WebSocket server (subprotocol `foxglove.websocket.v1`, the public
//! protocol Foxglove's app and SDKs speak) that streams the channels of
//! [`crate::flight_channels`] to every client that subscribes.
//!
//! It speaks the part of the protocol a viewer needs: `serverInfo` and `advertise` on
//! connection, `subscribe` and `unsubscribe` from the client, binary message data (opcode 1) and
//! time (opcode 2, the simulated time) frames; anything else a client sends is answered with an
//! error `status` naming it. It never touches a loop: the log writer thread hands it each
//! message it is to stream ([`LiveServer::publish`]), which queues a copy for each subscribed
//! client and never waits; each client has a thread of its own that writes to its socket. A
//! client that cannot take its messages (slow, or stuck) has them dropped and counted, in its
//! queue or in its socket's write buffer; it never holds up another client or the writer.

use std::collections::HashMap;
use std::io;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use serde_json::{Value, json};
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Message, WebSocket};

use crate::flight_channels::Channel;

/// The subprotocol of the Foxglove WebSocket protocol, version 1.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Where the live view listens unless told otherwise: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Messages queued per client before new ones are dropped.
const CLIENT_QUEUE: usize = 1024;
/// Bytes a client's socket may hold back in its write buffer before messages are dropped.
const MAX_WRITE_BUFFER: usize = 1024 * 1024;
/// How long a client's thread waits on its socket at a time (it also serves its queue).
const POLL: Duration = Duration::from_millis(5);

/// A channel's id on the wire: its index, from 1.
fn channel_id(c: Channel) -> u32 {
    c.index() as u32 + 1
}

/// What the live view did, for the report.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct LiveFigures {
    pub addr: String,
    /// Clients that connected (and completed the handshake).
    pub clients: u64,
    /// Messages written to clients' sockets.
    pub sent: u64,
    /// Messages a client could not take (its queue or its socket buffer was full).
    pub dropped: u64,
}

enum Outgoing {
    Data {
        channel: Channel,
        log_time: u64,
        payload: Arc<[u8]>,
    },
}

struct Client {
    tx: SyncSender<Outgoing>,
    /// Per channel, the client's subscription id.
    subs: Mutex<[Option<u32>; Channel::ALL.len()]>,
    alive: AtomicBool,
}

struct Shared {
    name: String,
    clients: Mutex<Vec<Arc<Client>>>,
    stop: AtomicBool,
    connected: AtomicU64,
    sent: AtomicU64,
    dropped: AtomicU64,
    threads: Mutex<Vec<JoinHandle<()>>>,
}

/// A running live view; cheap to clone (every clone is the same server).
#[derive(Clone)]
pub struct LiveServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("addr", &self.addr)
            .finish()
    }
}

impl LiveServer {
    /// Listens on `addr` now (an address in use fails here) and accepts clients from then on;
    /// `name` is what `serverInfo` says.
    pub fn start(addr: SocketAddr, name: &str) -> io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        let addr = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let shared = Arc::new(Shared {
            name: name.to_owned(),
            clients: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
            connected: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            threads: Mutex::new(Vec::new()),
        });
        let s = Arc::clone(&shared);
        let acceptor = std::thread::Builder::new()
            .name("live-accept".into())
            .spawn(move || accept_loop(listener, s))?;
        if let Ok(mut t) = shared.threads.lock() {
            t.push(acceptor);
        }
        Ok(Self { addr, shared })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Whether any client subscribes to `channel` now.
    pub fn wants(&self, channel: Channel) -> bool {
        let Ok(clients) = self.shared.clients.lock() else {
            return false;
        };
        clients.iter().any(|c| {
            c.subs
                .lock()
                .map(|s| s[channel.index()].is_some())
                .unwrap_or(false)
        })
    }

    /// Queues `payload` of `channel` (at simulated time `log_time`, ns) for every client that
    /// subscribes to it; a client whose queue is full has it dropped and counted. Never waits.
    pub fn publish(&self, channel: Channel, log_time: u64, payload: &[u8]) {
        let Ok(mut clients) = self.shared.clients.lock() else {
            return;
        };
        clients.retain(|c| c.alive.load(Ordering::Acquire));
        let mut shared_payload: Option<Arc<[u8]>> = None;
        for c in clients.iter() {
            let subscribed = c
                .subs
                .lock()
                .map(|s| s[channel.index()].is_some())
                .unwrap_or(false);
            if !subscribed {
                continue;
            }
            let payload = shared_payload
                .get_or_insert_with(|| Arc::from(payload))
                .clone();
            match c.tx.try_send(Outgoing::Data {
                channel,
                log_time,
                payload,
            }) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(TrySendError::Disconnected(_)) => c.alive.store(false, Ordering::Release),
            }
        }
    }

    pub fn figures(&self) -> LiveFigures {
        LiveFigures {
            addr: self.addr.to_string(),
            clients: self.shared.connected.load(Ordering::Relaxed),
            sent: self.shared.sent.load(Ordering::Relaxed),
            dropped: self.shared.dropped.load(Ordering::Relaxed),
        }
    }

    /// Closes every connection and stops its threads (what was queued and not sent is dropped
    /// and counted).
    pub fn stop(&self) -> LiveFigures {
        self.shared.stop.store(true, Ordering::Release);
        let threads = self
            .shared
            .threads
            .lock()
            .map(|mut t| std::mem::take(&mut *t))
            .unwrap_or_default();
        for t in threads {
            let _ = t.join();
        }
        self.figures()
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    while !shared.stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, peer)) => {
                let s = Arc::clone(&shared);
                let spawned = std::thread::Builder::new()
                    .name("live-client".into())
                    .spawn(move || serve(stream, peer, s));
                match spawned {
                    Ok(h) => {
                        if let Ok(mut t) = shared.threads.lock() {
                            t.push(h);
                        }
                    }
                    Err(e) => tracing::warn!("live view: no thread for client {peer}: {e}"),
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => {
                tracing::debug!("live view: accept: {e}");
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

/// The handshake's answer: the Foxglove subprotocol, or a refusal naming it.
#[allow(clippy::result_large_err)]
fn choose_subprotocol(req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
    let offered = req
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL);
    if offered {
        resp.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(resp)
    } else {
        let mut e = ErrorResponse::new(Some(format!(
            "this is a Foxglove WebSocket server: ask for the subprotocol {SUBPROTOCOL}"
        )));
        *e.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
        Err(e)
    }
}

fn server_info(name: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": ["time"],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": hil_loop::clock::monotonic_ns().to_string(),
    })
    .to_string()
}

fn advertise() -> String {
    let channels: Vec<Value> = Channel::ALL
        .iter()
        .map(|c| {
            json!({
                "id": channel_id(*c),
                "topic": c.topic(),
                "encoding": "json",
                "schemaName": c.schema_name(),
                "schema": c.schema(),
                "schemaEncoding": "jsonschema",
            })
        })
        .collect();
    json!({"op": "advertise", "channels": channels}).to_string()
}

fn status(level: u8, message: &str) -> Message {
    Message::text(json!({"op": "status", "level": level, "message": message}).to_string())
}

/// One client, on its own thread, until it goes or the server stops.
fn serve(stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) {
    // A client that connects and never finishes its handshake must not keep a thread forever.
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(Duration::from_secs(2)));
    let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
    let _ = stream.set_nodelay(true);
    let config = WebSocketConfig::default()
        .write_buffer_size(64 * 1024)
        .max_write_buffer_size(MAX_WRITE_BUFFER);
    let mut ws = match tungstenite::accept_hdr_with_config(stream, choose_subprotocol, Some(config))
    {
        Ok(ws) => ws,
        Err(e) => {
            tracing::info!("live view: {peer}: handshake refused: {e}");
            return;
        }
    };
    let _ = ws.get_ref().set_read_timeout(Some(POLL));
    // A stuck client's socket fills: a write then gives up quickly and the message waits in
    // the write buffer (or, past it, is dropped).
    let _ = ws.get_ref().set_write_timeout(Some(POLL));
    let (tx, rx) = sync_channel(CLIENT_QUEUE);
    let client = Arc::new(Client {
        tx,
        subs: Mutex::new([None; Channel::ALL.len()]),
        alive: AtomicBool::new(true),
    });
    let hello = [
        Message::text(server_info(&shared.name)),
        Message::text(advertise()),
    ];
    for m in hello {
        if ws.send(m).is_err() {
            return;
        }
    }
    shared.connected.fetch_add(1, Ordering::Relaxed);
    tracing::info!("live view: {peer} connected");
    if let Ok(mut clients) = shared.clients.lock() {
        clients.push(Arc::clone(&client));
    }
    run_client(&mut ws, &rx, &client, &shared);
    client.alive.store(false, Ordering::Release);
    // Whatever it still had queued will not be sent.
    let left = rx.try_iter().count() as u64;
    shared.dropped.fetch_add(left, Ordering::Relaxed);
    let _ = ws.close(None);
    let _ = ws.flush();
    tracing::info!("live view: {peer} gone");
}

fn run_client(
    ws: &mut WebSocket<TcpStream>,
    rx: &Receiver<Outgoing>,
    client: &Client,
    shared: &Shared,
) {
    let mut last_time_sent = None;
    let mut frame = Vec::with_capacity(4096);
    loop {
        if shared.stop.load(Ordering::Acquire) {
            return;
        }
        match ws.read() {
            Ok(Message::Text(text)) => {
                if let Some(reply) = handle_request(text.as_str(), client) {
                    let _ = ws.write(reply);
                }
            }
            Ok(Message::Binary(_)) => {
                let _ = ws.write(status(
                    2,
                    "binary messages from a client (client publish) are not supported",
                ));
            }
            Ok(Message::Close(_)) => return,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return,
        }
        // Until the socket pushes back: then what is left waits in the queue (which, full,
        // drops new messages and counts them).
        while let Ok(out) = rx.try_recv() {
            let Outgoing::Data {
                channel,
                log_time,
                payload,
            } = out;
            let Some(sub) = client.subs.lock().ok().and_then(|s| s[channel.index()]) else {
                continue;
            };
            if last_time_sent.is_none_or(|t| log_time > t) {
                frame.clear();
                frame.push(2);
                frame.extend_from_slice(&log_time.to_le_bytes());
                // A time frame that does not fit is simply not sent: the next one says more.
                if write_frame(ws, &frame) == Written::Gone {
                    return;
                }
                last_time_sent = Some(log_time);
            }
            frame.clear();
            frame.push(1);
            frame.extend_from_slice(&sub.to_le_bytes());
            frame.extend_from_slice(&log_time.to_le_bytes());
            frame.extend_from_slice(&payload);
            match write_frame(ws, &frame) {
                Written::Sent => {
                    shared.sent.fetch_add(1, Ordering::Relaxed);
                }
                Written::Buffered => {
                    shared.sent.fetch_add(1, Ordering::Relaxed);
                    break;
                }
                Written::Full => {
                    shared.dropped.fetch_add(1, Ordering::Relaxed);
                    break;
                }
                Written::Gone => return,
            }
            if shared.stop.load(Ordering::Acquire) {
                return;
            }
        }
        match ws.flush() {
            Ok(()) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return,
        }
    }
}

#[derive(Debug, PartialEq, Eq)]
enum Written {
    /// On its way to the socket.
    Sent,
    /// Kept in the write buffer: the socket is full for now.
    Buffered,
    /// The write buffer is full too: dropped.
    Full,
    /// The connection is gone.
    Gone,
}

/// Queues one binary frame.
fn write_frame(ws: &mut WebSocket<TcpStream>, frame: &[u8]) -> Written {
    match ws.write(Message::binary(frame.to_vec())) {
        Ok(()) => Written::Sent,
        Err(tungstenite::Error::WriteBufferFull(_)) => Written::Full,
        Err(tungstenite::Error::Io(e))
            if matches!(
                e.kind(),
                io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
            ) =>
        {
            Written::Buffered
        }
        Err(_) => Written::Gone,
    }
}

/// A client's request: subscribe or unsubscribe; an answer (an error status) for anything else.
fn handle_request(text: &str, client: &Client) -> Option<Message> {
    let v: Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => return Some(status(2, &format!("not a JSON message: {e}"))),
    };
    let op = v.get("op").and_then(Value::as_str).unwrap_or_default();
    let Ok(mut subs) = client.subs.lock() else {
        return None;
    };
    match op {
        "subscribe" => {
            let Some(list) = v.get("subscriptions").and_then(Value::as_array) else {
                return Some(status(2, "subscribe: no `subscriptions` array"));
            };
            let mut bad = Vec::new();
            for s in list {
                let id = s.get("id").and_then(Value::as_u64);
                let ch = s.get("channelId").and_then(Value::as_u64);
                match (id, ch) {
                    (Some(id), Some(ch))
                        if id <= u32::MAX as u64 && ch >= 1 && ch <= Channel::ALL.len() as u64 =>
                    {
                        subs[(ch - 1) as usize] = Some(id as u32);
                    }
                    _ => bad.push(s.to_string()),
                }
            }
            (!bad.is_empty()).then(|| {
                status(
                    2,
                    &format!(
                        "subscribe: not a subscription to an advertised channel: {}",
                        bad.join(", ")
                    ),
                )
            })
        }
        "unsubscribe" => {
            let Some(ids) = v.get("subscriptionIds").and_then(Value::as_array) else {
                return Some(status(2, "unsubscribe: no `subscriptionIds` array"));
            };
            let ids: HashMap<u64, ()> = ids
                .iter()
                .filter_map(Value::as_u64)
                .map(|i| (i, ()))
                .collect();
            for s in subs.iter_mut() {
                if s.is_some_and(|id| ids.contains_key(&(id as u64))) {
                    *s = None;
                }
            }
            None
        }
        other => Some(status(
            2,
            &format!("`{other}` is not supported by this server (subscribe, unsubscribe)"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn client() -> (Client, Receiver<Outgoing>) {
        let (tx, rx) = sync_channel(4);
        (
            Client {
                tx,
                subs: Mutex::new([None; Channel::ALL.len()]),
                alive: AtomicBool::new(true),
            },
            rx,
        )
    }

    #[test]
    fn a_client_subscribes_and_unsubscribes_by_the_ids_it_chose() {
        let (c, _rx) = client();
        let r = handle_request(
            r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":1},{"id":8,"channelId":5}]}"#,
            &c,
        );
        assert!(r.is_none());
        assert_eq!(c.subs.lock().unwrap()[0], Some(7));
        assert_eq!(c.subs.lock().unwrap()[Channel::Tf.index()], Some(8));
        handle_request(r#"{"op":"unsubscribe","subscriptionIds":[7]}"#, &c);
        assert_eq!(c.subs.lock().unwrap()[0], None);
        assert_eq!(c.subs.lock().unwrap()[Channel::Tf.index()], Some(8));
    }

    #[test]
    fn a_bad_request_is_answered_with_an_error_status_naming_it() {
        let (c, _rx) = client();
        for (req, says) in [
            ("{not json", "not a JSON message"),
            (r#"{"op":"subscribe"}"#, "no `subscriptions`"),
            (
                r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":99}]}"#,
                "channelId\":99",
            ),
            (
                r#"{"op":"getParameters"}"#,
                "`getParameters` is not supported",
            ),
        ] {
            let Some(Message::Text(t)) = handle_request(req, &c) else {
                panic!("{req}: no answer");
            };
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            assert_eq!(v["op"], "status");
            assert_eq!(v["level"], 2);
            assert!(v["message"].as_str().unwrap().contains(says), "{req}: {t}");
        }
    }

    #[test]
    fn the_advertisement_names_every_channel_with_its_schema() {
        let v: Value = serde_json::from_str(&advertise()).unwrap();
        let chans = v["channels"].as_array().unwrap();
        assert_eq!(chans.len(), Channel::ALL.len());
        assert!(chans.iter().any(|c| c["topic"] == "/tf"
            && c["schemaName"] == "foxglove.FrameTransform"
            && c["encoding"] == "json"));
    }
}
