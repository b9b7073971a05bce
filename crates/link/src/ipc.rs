//! The iceoryx2 plumbing: one node per process, an [`Outbox`] per message it publishes and an
//! [`Inbox`] per message it takes, each paired with an event service that wakes the reader.
//!
//! Every service of a run is opened with the settings of the contract ([`crate::contract`]),
//! whichever process comes first; a service a peer made otherwise (another layout, type name,
//! iceoryx2 version or settings) is refused with [`IpcError::Contract`], naming the mismatch. Samples are loaned from shared memory, written in place and sent; a reader copies the
//! few hundred bytes out and releases the slot at once, so a slow reader never holds the writer's
//! memory.
//!
//! ```no_run
//! use hil_link::ipc::{Inbox, IpcOptions, Outbox, open_node};
//! use hil_link::messages::State;
//! use hil_link::topics::Topics;
//!
//! let ipc = IpcOptions::with_prefix("doc_");
//! let config = ipc.config().unwrap();
//! let node = open_node("hil-doc", &config).unwrap();
//! let topics = Topics::new("doc".parse().unwrap());
//! let out: Outbox<State> = Outbox::open(&node, &topics.state(), &topics.state_event()).unwrap();
//! let inbox: Inbox<State> = Inbox::open(&node, &topics.state(), &topics.state_event()).unwrap();
//! ```

use std::cell::Cell;
use std::fmt::Debug;
use std::mem::MaybeUninit;
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use thiserror::Error;

use crate::contract;

/// Longest a service name may be once the run id is in it.
const MAX_SERVICE_NAME: usize = 255;

/// Which iceoryx2 domain a run lives in: the file prefix (in /dev/shm and the iceoryx2 folder)
/// and, optionally, the folder itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcOptions {
    pub prefix: String,
    pub root: Option<String>,
}

impl Default for IpcOptions {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.into(),
            root: None,
        }
    }
}

/// iceoryx2's own default prefix.
pub const DEFAULT_PREFIX: &str = "iox2_";

#[derive(Debug, Error)]
pub enum IpcError {
    #[error("--iox2-prefix `{0}` must be 1 to 32 characters of A-Z, a-z, 0-9, `_` and `-`")]
    BadPrefix(String),
    #[error("--iox2-root `{0}` is not an absolute path iceoryx2 accepts")]
    BadRoot(String),
    #[error("cannot create the iceoryx2 node `{name}`: {detail}")]
    Node { name: String, detail: String },
    #[error("cannot open the iceoryx2 service `{service}`: {detail}")]
    Service { service: String, detail: String },
    #[error("cannot create a {port} on `{service}`: {detail}")]
    Port {
        service: String,
        port: &'static str,
        detail: String,
    },
    /// A peer made the service otherwise than the contract says: another layout, type name,
    /// iceoryx2 version or settings.
    #[error(
        "the iceoryx2 service `{service}` does not match the contract (`hil contract --json`, \
         docs/contract.md): {mismatch}"
    )]
    Contract { service: String, mismatch: String },
    #[error("cannot list the iceoryx2 nodes: {0}")]
    List(String),
    #[error("iceoryx2 {what} failed on `{service}`: {detail}")]
    Io {
        service: String,
        what: &'static str,
        detail: String,
    },
}

/// Whether an error is a peer's breach of the contract (bad input, exit code 2, where the
/// command reports it), rather than a failure of the machine.
pub trait ContractBreach {
    fn breaks_contract(&self) -> bool;
}

impl ContractBreach for IpcError {
    fn breaks_contract(&self) -> bool {
        matches!(self, IpcError::Contract { .. })
    }
}

impl IpcOptions {
    pub fn with_prefix(prefix: &str) -> Self {
        Self {
            prefix: prefix.into(),
            root: None,
        }
    }

    /// The iceoryx2 configuration of this domain.
    pub fn config(&self) -> Result<Config, IpcError> {
        let ok = !self.prefix.is_empty()
            && self.prefix.len() <= 32
            && self
                .prefix
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !ok {
            return Err(IpcError::BadPrefix(self.prefix.clone()));
        }
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(|_| IpcError::BadPrefix(self.prefix.clone()))?;
        if let Some(root) = &self.root {
            let path = Path::new(root.as_bytes()).map_err(|_| IpcError::BadRoot(root.clone()))?;
            if !root.starts_with('/') {
                return Err(IpcError::BadRoot(root.clone()));
            }
            config.global.set_root_path(&path);
        }
        Ok(config)
    }
}

/// A node of the domain, with iceoryx2's own signal handling off: the processes handle
/// SIGINT and SIGTERM themselves (see [`hil_loop::shutdown`]).
pub fn open_node(name: &str, config: &Config) -> Result<Node<ipc::Service>, IpcError> {
    let err = |detail: String| IpcError::Node {
        name: name.to_owned(),
        detail,
    };
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err(format!("{e:?}")))
}

/// A node of the domain as iceoryx2 lists it: its name and process, where its details are
/// readable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2's id of the node (hex), unique in the domain.
    pub id: String,
    /// `hil-<role>-<run_id>` for ours; empty when its details are gone.
    pub name: String,
    pub pid: Option<i32>,
    pub executable: String,
}

impl NodeInfo {
    fn of(view: &impl NodeView) -> Self {
        let details = view.details().as_ref();
        Self {
            id: view.id().to_string(),
            name: details.map_or(String::new(), |d| d.name().as_str().to_owned()),
            pid: details.map(|d| d.process_id().value()),
            executable: details.map_or(String::new(), |d| d.executable().to_string()),
        }
    }
}

/// What [`remove_stale_resources`] found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StaleCleanup {
    pub dead_nodes: usize,
    pub removed: usize,
    pub failed: usize,
    /// The dead nodes, each with whether its resources were removed.
    pub dead: Vec<(NodeInfo, bool)>,
    /// The live nodes, left alone.
    pub alive: Vec<NodeInfo>,
    /// Nodes iceoryx2 could not tell alive or dead (another user's, or half made), left alone.
    pub unknown: usize,
}

/// Removes the resources of every dead node of the domain (a process killed before it could
/// clean up). Never touches the resources of a live node.
pub fn remove_stale_resources(config: &Config) -> Result<StaleCleanup, IpcError> {
    let mut report = StaleCleanup::default();
    Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Dead(view) => {
                report.dead_nodes += 1;
                let info = NodeInfo::of(&view);
                let removed = match view.try_remove_stale_resources() {
                    Ok(()) => {
                        report.removed += 1;
                        true
                    }
                    Err(e) => {
                        report.failed += 1;
                        tracing::warn!(
                            "iceoryx2: cannot remove the resources of the dead node {}: {e:?}",
                            info.id
                        );
                        false
                    }
                };
                report.dead.push((info, removed));
            }
            NodeState::Alive(view) => report.alive.push(NodeInfo::of(&view)),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => report.unknown += 1,
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List(format!("{e:?}")))?;
    Ok(report)
}

/// Every file of the domain: in /dev/shm and in its iceoryx2 folder (sockets included), whose
/// name starts with the domain's prefix. A prefix that begins another domain's prefix matches
/// that domain's files too.
pub fn domain_files(config: &Config) -> Vec<std::path::PathBuf> {
    let prefix = config.global.prefix.to_string();
    let mut files = Vec::new();
    let mut stack = vec![
        std::path::PathBuf::from("/dev/shm"),
        std::path::PathBuf::from(config.global.root_path().to_string()),
    ];
    while let Some(dir) = stack.pop() {
        let shm = dir.as_os_str() == "/dev/shm";
        for e in std::fs::read_dir(&dir)
            .into_iter()
            .flatten()
            .filter_map(Result::ok)
        {
            let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
            if is_dir && !shm {
                stack.push(e.path());
            } else if !is_dir && e.file_name().to_string_lossy().starts_with(&prefix) {
                files.push(e.path());
            }
        }
    }
    files.sort();
    files
}

/// Nodes of the domain, alive or not.
pub fn node_count(config: &Config) -> Result<usize, IpcError> {
    let mut n = 0;
    Node::<ipc::Service>::list(config, |_| {
        n += 1;
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List(format!("{e:?}")))?;
    Ok(n)
}

/// Removes the domain's global management segment (16 bytes in /dev/shm holding iceoryx2's
/// node counter, kept by design after the last node leaves) once no node of the domain is left,
/// so that a clean stop leaves no file behind. Node ids also carry the pid and creation time, so
/// a counter that starts again cannot collide. Returns whether it was removed.
pub fn remove_domain_if_empty(config: &Config) -> Result<bool, IpcError> {
    if node_count(config)? > 0 {
        return Ok(false);
    }
    // Safety: no node of this domain exists (checked just above), which is the condition
    // iceoryx2 states for removing the segment.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(config) }.map_err(|e| {
        IpcError::Io {
            service: "global management segment".into(),
            what: "remove",
            detail: format!("{e:?}"),
        }
    })
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    if name.len() > MAX_SERVICE_NAME {
        return Err(IpcError::Service {
            service: name.into(),
            detail: "name too long".into(),
        });
    }
    ServiceName::new(name).map_err(|e| IpcError::Service {
        service: name.into(),
        detail: format!("{e:?}"),
    })
}

fn open_pub_sub<T: Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>, IpcError> {
    let set = contract::pub_sub_settings(name);
    let service = service_name(name)?;
    node.service_builder(&service)
        .publish_subscribe::<T>()
        .max_publishers(set.max_publishers)
        .max_subscribers(set.max_subscribers)
        .max_nodes(set.max_nodes)
        .subscriber_max_buffer_size(set.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(set.subscriber_max_borrowed_samples)
        .history_size(set.history_size)
        .enable_safe_overflow(set.enable_safe_overflow)
        .open_or_create()
        .map_err(|e| {
            use iceoryx2::service::builder::publish_subscribe::{
                PublishSubscribeOpenError as Open, PublishSubscribeOpenOrCreateError as E,
            };
            match e {
                E::PublishSubscribeOpenError(
                    Open::IncompatibleTypes
                    | Open::VersionMismatch
                    | Open::ServiceInCorruptedState
                    | Open::IncompatibleOverflowBehavior
                    | Open::DoesNotSupportRequestedMinBufferSize
                    | Open::DoesNotSupportRequestedMinHistorySize
                    | Open::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                    | Open::DoesNotSupportRequestedAmountOfPublishers
                    | Open::DoesNotSupportRequestedAmountOfSubscribers
                    | Open::DoesNotSupportRequestedAmountOfNodes,
                ) => IpcError::Contract {
                    service: name.into(),
                    mismatch: explain_pub_sub::<T>(node.config(), &service, name, &e),
                },
                other => IpcError::Service {
                    service: name.into(),
                    detail: format!("{other:?}"),
                },
            }
        })
}

/// What the existing service `name` holds that the contract does not: its payload type, its
/// iceoryx2 version, or its settings, read from the service itself.
#[cold]
fn explain_pub_sub<T: ZeroCopySend>(
    config: &Config,
    service: &ServiceName,
    name: &str,
    err: &impl Debug,
) -> String {
    tracing::debug!("iceoryx2 refused `{name}`: {err:?}");
    use iceoryx2::service::Service as _;
    use iceoryx2::service::messaging_pattern::MessagingPattern;
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;
    // Safety: type_name has no preconditions; it is unsafe only to implement.
    let ours = contract::PayloadType {
        type_name: unsafe { <T as ZeroCopySend>::type_name() }.to_owned(),
        size: std::mem::size_of::<T>(),
        align: std::mem::align_of::<T>(),
    };
    let details = match ipc::Service::details(service, config, MessagingPattern::PublishSubscribe) {
        Ok(Some(d)) => d,
        // A service of another iceoryx2 version does not even read back.
        _ => {
            return format!(
                "iceoryx2 {} (the contract's) cannot read it: a peer of another iceoryx2 version \
                 made it (every peer must use iceoryx2 {}), or one that crashed while making it \
                 left it half made (`hil clean` removes what dead nodes left)",
                contract::iceoryx2_version(),
                contract::iceoryx2_version()
            );
        }
    };
    let st = &details.static_details;
    let version = st.iceoryx2_version().to_string();
    if version != contract::iceoryx2_version() {
        return format!(
            "it was made with iceoryx2 {version}, and the contract is iceoryx2 {}: every peer \
             must use iceoryx2 {}",
            contract::iceoryx2_version(),
            contract::iceoryx2_version()
        );
    }
    let StaticPattern::PublishSubscribe(ps) = st.messaging_pattern() else {
        return format!("it is not a publish-subscribe service ({err:?})");
    };
    let p = &ps.message_type_details().payload;
    let theirs = contract::PayloadType {
        type_name: p.type_name().to_string(),
        size: p.size(),
        align: p.alignment(),
    };
    if theirs != ours {
        let mut what = Vec::new();
        if theirs.type_name != ours.type_name {
            what.push("type name");
        }
        if theirs.size != ours.size {
            what.push("size");
        }
        if theirs.align != ours.align {
            what.push("alignment");
        }
        return format!(
            "its payload is {theirs}, where the contract's is {ours} (another {}): a peer with \
             another mirror of the message made it",
            what.join(", ")
        );
    }
    let want = contract::pub_sub_settings(name);
    let got = contract::PubSubSettings {
        history_size: ps.history_size(),
        subscriber_max_buffer_size: ps.subscriber_max_buffer_size(),
        subscriber_max_borrowed_samples: ps.subscriber_max_borrowed_samples(),
        max_publishers: ps.max_publishers(),
        max_subscribers: ps.max_subscribers(),
        max_nodes: ps.max_nodes(),
        enable_safe_overflow: ps.has_safe_overflow(),
    };
    let diff: Vec<String> = [
        ("history_size", got.history_size, want.history_size),
        (
            "subscriber_max_buffer_size",
            got.subscriber_max_buffer_size,
            want.subscriber_max_buffer_size,
        ),
        (
            "subscriber_max_borrowed_samples",
            got.subscriber_max_borrowed_samples,
            want.subscriber_max_borrowed_samples,
        ),
        ("max_publishers", got.max_publishers, want.max_publishers),
        ("max_subscribers", got.max_subscribers, want.max_subscribers),
        ("max_nodes", got.max_nodes, want.max_nodes),
        (
            "enable_safe_overflow",
            usize::from(got.enable_safe_overflow),
            usize::from(want.enable_safe_overflow),
        ),
    ]
    .iter()
    .filter(|(_, g, w)| g != w)
    .map(|(k, g, w)| format!("{k} {g} (contract: {w})"))
    .collect();
    format!("it was made with other settings: {}", diff.join(", "))
}

fn open_event(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<event::PortFactory<ipc::Service>, IpcError> {
    let set = contract::event_settings();
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(set.max_notifiers)
        .max_listeners(set.max_listeners)
        .max_nodes(set.max_nodes)
        .event_id_max_value(set.event_id_max_value)
        .open_or_create()
        .map_err(|e| {
            use iceoryx2::service::builder::event::{
                EventOpenError as Open, EventOpenOrCreateError as E,
            };
            match e {
                E::EventOpenError(
                    Open::DoesNotSupportRequestedAmountOfNotifiers
                    | Open::DoesNotSupportRequestedAmountOfListeners
                    | Open::DoesNotSupportRequestedAmountOfNodes
                    | Open::DoesNotSupportRequestedMaxEventId
                    | Open::IncompatibleMessagingPattern
                    | Open::VersionMismatch,
                ) => IpcError::Contract {
                    service: name.into(),
                    mismatch: format!(
                        "it was made by a peer with other event settings or another iceoryx2 \
                         version ({e:?}); the contract: max_notifiers {}, max_listeners {}, \
                         max_nodes {}, event_id_max_value {}, iceoryx2 {}",
                        set.max_notifiers,
                        set.max_listeners,
                        set.max_nodes,
                        set.event_id_max_value,
                        contract::iceoryx2_version()
                    ),
                },
                other => IpcError::Service {
                    service: name.into(),
                    detail: format!("{other:?}"),
                },
            }
        })
}

/// A loaned sample, not yet written.
type Loan<T> = iceoryx2::sample_mut_uninit::SampleMutUninit<ipc::Service, MaybeUninit<T>, ()>;

/// A message the process publishes, and the event that wakes its readers.
///
/// It keeps the next sample loaned: [`Outbox::send`] writes into the sample loaned after the
/// previous send, and loans the next one once this one is out. The loan (iceoryx2 reclaims the
/// samples its readers released, and allocates: eclipse-iceoryx/iceoryx2#101) is then off the
/// path from the moment the message exists to the moment its reader can take it.
pub struct Outbox<T: Debug + ZeroCopySend + Copy + 'static> {
    // Before the publisher: a loan is given back before its port goes.
    ready: Cell<Option<Loan<T>>>,
    name: String,
    service: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    publisher: Publisher<ipc::Service, T, ()>,
    _event: event::PortFactory<ipc::Service>,
    notifier: Notifier<ipc::Service>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Outbox<T> {
    /// Opens (or creates) `topic` and its `event` service. A new State reader receives the last
    /// sample at once (history 1); commands have no history, an old one answers nothing.
    pub fn open(node: &Node<ipc::Service>, topic: &str, event: &str) -> Result<Self, IpcError> {
        let service = open_pub_sub::<T>(node, topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::Port {
                service: topic.into(),
                port: "publisher",
                detail: format!("{e:?}"),
            })?;
        let ev = open_event(node, event)?;
        let notifier = ev.notifier_builder().create().map_err(|e| IpcError::Port {
            service: event.into(),
            port: "notifier",
            detail: format!("{e:?}"),
        })?;
        Ok(Self {
            ready: Cell::new(None),
            name: topic.to_owned(),
            service,
            publisher,
            _event: ev,
            notifier,
        })
    }

    /// Writes `msg` in place into the sample loaned beforehand (or loans one now) and sends it;
    /// then loans the next. Allocation-free in our code.
    #[inline]
    pub fn send(&self, msg: T) -> Result<(), IpcError> {
        let sample = match self.ready.take() {
            Some(sample) => sample,
            None => hil_loop::alloc_count::in_ipc(|| self.publisher.loan_uninit())
                .map_err(|e| self.io("loan", e))?,
        };
        let sample = sample.write_payload(msg);
        hil_loop::alloc_count::in_ipc(|| sample.send()).map_err(|e| self.io("send", e))?;
        // A loan refused now (every sample still held by slow readers) is not this message's
        // failure: the next send loans again, and says so if it still cannot.
        self.ready
            .set(hil_loop::alloc_count::in_ipc(|| self.publisher.loan_uninit()).ok());
        Ok(())
    }

    /// Wakes every reader waiting on the event.
    #[inline]
    pub fn notify(&self) -> Result<(), IpcError> {
        hil_loop::alloc_count::in_ipc(|| self.notifier.notify())
            .map_err(|e| self.io("notify", e))?;
        Ok(())
    }

    /// Subscribers connected to this message now.
    pub fn readers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    pub fn topic(&self) -> &str {
        &self.name
    }

    #[cold]
    fn io(&self, what: &'static str, e: impl Debug) -> IpcError {
        IpcError::Io {
            service: self.name.clone(),
            what,
            detail: format!("{e:?}"),
        }
    }
}

/// A message the process takes, and the event it can sleep on.
pub struct Inbox<T: Debug + ZeroCopySend + Copy + 'static> {
    name: String,
    service: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    _event: event::PortFactory<ipc::Service>,
    listener: Listener<ipc::Service>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Inbox<T> {
    pub fn open(node: &Node<ipc::Service>, topic: &str, event: &str) -> Result<Self, IpcError> {
        let service = open_pub_sub::<T>(node, topic)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Port {
                service: topic.into(),
                port: "subscriber",
                detail: format!("{e:?}"),
            })?;
        let ev = open_event(node, event)?;
        let listener = ev.listener_builder().create().map_err(|e| IpcError::Port {
            service: event.into(),
            port: "listener",
            detail: format!("{e:?}"),
        })?;
        Ok(Self {
            name: topic.to_owned(),
            service,
            subscriber,
            _event: ev,
            listener,
        })
    }

    /// The oldest sample not yet taken, copied out of shared memory (its slot is released at
    /// once); allocation-free.
    #[inline]
    pub fn receive(&self) -> Result<Option<T>, IpcError> {
        match hil_loop::alloc_count::in_ipc(|| self.subscriber.receive()) {
            Ok(Some(sample)) => Ok(Some(*sample)),
            Ok(None) => Ok(None),
            Err(e) => Err(self.io("receive", e)),
        }
    }

    /// Sleeps until a writer notifies or `timeout` passes; returns whether it was woken. A
    /// signal that interrupts the sleep (SIGCONT after a SIGSTOP, say) is an early wake-up with
    /// nothing, not an error: the caller looks at the messages and the clock again.
    #[inline]
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        // iceoryx2 hands the timeout to SO_RCVTIMEO in whole microseconds, where 0 means "block
        // for ever": under 1 µs it would sleep until the next notification, for ever if the
        // writer is gone (seen: a controller waiting 17 min on a dead plant). Look, don't sleep.
        if timeout < Duration::from_micros(1) {
            return match hil_loop::alloc_count::in_ipc(|| self.listener.try_wait(|_| {})) {
                Ok(n) => Ok(n > 0),
                Err(e) => Err(self.io("event try_wait", e)),
            };
        }
        match hil_loop::alloc_count::in_ipc(|| self.listener.timed_wait(|_| {}, timeout)) {
            Ok(n) => Ok(n > 0),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(self.io("event wait", e)),
        }
    }

    /// Drops pending wake-ups without sleeping.
    #[inline]
    pub fn clear_events(&self) -> Result<(), IpcError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| self.io("event try_wait", e))?;
        Ok(())
    }

    /// Publishers connected to this message now.
    pub fn writers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    pub fn topic(&self) -> &str {
        &self.name
    }

    #[cold]
    fn io(&self, what: &'static str, e: impl Debug) -> IpcError {
        IpcError::Io {
            service: self.name.clone(),
            what,
            detail: format!("{e:?}"),
        }
    }
}

/// Calls [`leave_domain`] when dropped: declared before a process's node, it runs after the
/// node is gone, on every way out of the process's run, errors included.
pub struct DomainGuard(Config);

impl DomainGuard {
    pub fn new(config: &Config) -> Self {
        Self(config.clone())
    }
}

impl Drop for DomainGuard {
    fn drop(&mut self) {
        leave_domain(&self.0);
    }
}

/// Joins the domain of `ipc` as the node `hil-<role>-<run_id>`, after removing the resources of
/// the domain's dead nodes. Keep the guard for as long as the node and drop it after: then the
/// last process out removes the domain's file.
pub fn join_domain(
    role: &str,
    run_id: &str,
    ipc: &IpcOptions,
) -> Result<(DomainGuard, Node<ipc::Service>), IpcError> {
    let config = ipc.config()?;
    secure_root(role, &config);
    let cleaned = remove_stale_resources(&config)?;
    if cleaned.dead_nodes > 0 {
        tracing::info!(
            "{role}: removed the stale resources of {} dead iceoryx2 node(s) ({} failed)",
            cleaned.removed,
            cleaned.failed
        );
    }
    let guard = DomainGuard::new(&config);
    let node = open_node(&format!("hil-{role}-{run_id}"), &config)?;
    restrict_segments(role, &ipc.prefix);
    Ok((guard, node))
}

/// The domain's iceoryx2 folder, owner only (0700). iceoryx2 makes its files 0600 but its
/// folders 0750 (umask 022): the group could list which services and nodes exist. A folder
/// made here is 0700 from the start; one of ours found more open is closed; another user's is
/// left alone (and iceoryx2 will then refuse or share it as the system allows).
fn secure_root(role: &str, config: &Config) {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let root = std::path::PathBuf::from(config.global.root_path().to_string());
    if !root.exists() {
        if let Err(e) = std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&root)
        {
            tracing::warn!("{role}: cannot create {}: {e}", root.display());
        }
        return;
    }
    let Ok(meta) = std::fs::metadata(&root) else {
        return;
    };
    // Safety: geteuid has no preconditions.
    let ours = meta.uid() == unsafe { libc::geteuid() };
    if ours && meta.mode() & 0o077 != 0 {
        match std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)) {
            Ok(()) => tracing::info!("{role}: {} is now owner-only (0700)", root.display()),
            Err(e) => tracing::warn!("{role}: cannot make {} owner-only: {e}", root.display()),
        }
    }
}

/// The domain's shared-memory files, owner only. iceoryx2 0.10 makes its segments 0600 but its
/// global management segment (`…global_mgmt`, created with the first node) 0666, writable by
/// every user; it is narrowed to 0600 here, right after the node that may have created it.
/// Processes of the same user open it as before; files of another user are left alone.
fn restrict_segments(role: &str, prefix: &str) {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return;
    };
    // Safety: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    for e in dir.filter_map(Result::ok) {
        if !e.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        let Ok(meta) = e.metadata() else { continue };
        if meta.uid() == me && meta.mode() & 0o077 != 0 {
            match std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600)) {
                Ok(()) => tracing::debug!("{role}: {} narrowed to 0600", e.path().display()),
                Err(err) => tracing::warn!("{role}: cannot narrow {}: {err}", e.path().display()),
            }
        }
    }
}

/// How long a leaving process waits for its peer to leave too, so that the last one out removes
/// the domain's management segment.
const LEAVE_GRACE: Duration = Duration::from_millis(300);

/// Called after the process dropped its node: removes the domain's last file once no node is
/// left (waiting briefly for a peer that is leaving at the same moment). Failures are logged,
/// never fatal: the resources of live nodes are never touched.
pub fn leave_domain(config: &Config) {
    let start = std::time::Instant::now();
    loop {
        match remove_domain_if_empty(config) {
            Ok(true) => return,
            Ok(false) if start.elapsed() < LEAVE_GRACE => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Ok(false) => return,
            Err(e) => {
                tracing::debug!("iceoryx2: {e}");
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::State;

    #[test]
    fn a_wait_shorter_than_a_microsecond_looks_and_returns_instead_of_sleeping_for_ever() {
        let root = tempfile::tempdir().unwrap();
        let ipc = IpcOptions {
            prefix: format!("hilu{}_", std::process::id()),
            root: Some(format!("{}/", root.path().display())),
        };
        let (_guard, node) = join_domain("test", "wait", &ipc).unwrap();
        let inbox: Inbox<State> =
            Inbox::open(&node, "hil/wait/state", "hil/wait/state/event").unwrap();
        // No writer will ever notify: a wait that slept until a notification would never end.
        for ns in [0, 1, 999] {
            assert!(!inbox.wait(Duration::from_nanos(ns)).unwrap(), "{ns} ns");
        }
        assert!(!inbox.wait(Duration::from_micros(50)).unwrap());
    }
}
