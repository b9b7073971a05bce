//! A node's link to its peer on the transport it was given: iceoryx2 (the framework), a UDP or
//! Unix socket baseline, or Zenoh between two hosts. Each link is a different type, so the
//! node's loop is handed the link it got ([`OnLink`]) instead of a value of one type.
//!
//! ```no_run
//! use hil_link::link::{Link, Transport};
//! use hil_link::messages::{RotorCommand, State};
//! use hil_link::ipc::IpcOptions;
//! use hil_link::topics::Topics;
//! use hil_node::connect::{ControllerSide, OnLink, connect};
//!
//! struct Count;
//! impl OnLink<RotorCommand, State> for Count {
//!     type Output = usize;
//!     fn on<L: Link<RotorCommand, State>>(self, link: L) -> usize {
//!         std::iter::from_fn(|| link.receive().ok().flatten()).count()
//!     }
//! }
//! let topics = Topics::new("demo".parse().unwrap());
//! let n = connect::<ControllerSide, _>(
//!     "controller", &Transport::Iceoryx2, &topics, &IpcOptions::default(), false, Count,
//! ).unwrap();
//! ```

use std::fmt::Debug;
use std::net::SocketAddr;
use std::path::PathBuf;

use hil_link::ipc::{IpcOptions, join_domain};
#[cfg(not(feature = "zenoh"))]
use hil_link::link::LinkError;
use hil_link::link::{IpcLink, Link, SocketLink, Transport, Wire};
use hil_link::messages::{RotorCommand, State};
use hil_link::signals::Signals;
use hil_link::topics::Topics;
use iceoryx2::prelude::ZeroCopySend;

use crate::error::NodeError;

/// A message one side of the rig sends or takes: on every transport.
pub trait Message: Debug + ZeroCopySend + Copy + Wire + Send + 'static {}
impl Message for State {}
impl Message for RotorCommand {}
impl Message for Signals {}

/// Which end of the rig a node is: what it sends, what it takes, where.
pub trait Side {
    type Out: Message;
    type In: Message;
    /// The (topic, event service) it publishes on, and the one it takes from.
    fn services(topics: &Topics) -> ((String, String), (String, String));
    /// Its own socket and its peer's, of a socket baseline's (plant, controller) pair.
    fn sockets<T: Clone>(plant: &T, controller: &T) -> (T, T);
}

/// The plant's end (the plant, or the bridge in its place): sends State, takes RotorCommand.
pub struct BodySide;
/// The controller's end: sends RotorCommand, takes State.
pub struct ControllerSide;

impl Side for BodySide {
    type Out = State;
    type In = RotorCommand;
    fn services(t: &Topics) -> ((String, String), (String, String)) {
        (
            (t.state(), t.state_event()),
            (t.rotor_cmd(), t.rotor_cmd_event()),
        )
    }
    fn sockets<T: Clone>(plant: &T, controller: &T) -> (T, T) {
        (plant.clone(), controller.clone())
    }
}

impl Side for ControllerSide {
    type Out = RotorCommand;
    type In = State;
    fn services(t: &Topics) -> ((String, String), (String, String)) {
        (
            (t.rotor_cmd(), t.rotor_cmd_event()),
            (t.state(), t.state_event()),
        )
    }
    fn sockets<T: Clone>(plant: &T, controller: &T) -> (T, T) {
        (controller.clone(), plant.clone())
    }
}

/// A model's plant: sends its outputs, takes its inputs, both Signals (docs/fmu.md).
pub struct ModelSide;
/// A model's controller: sends the inputs, takes the outputs.
pub struct ModelControllerSide;

impl Side for ModelSide {
    type Out = Signals;
    type In = Signals;
    fn services(t: &Topics) -> ((String, String), (String, String)) {
        (
            (t.signals(), t.signals_event()),
            (t.inputs(), t.inputs_event()),
        )
    }
    fn sockets<T: Clone>(plant: &T, controller: &T) -> (T, T) {
        (plant.clone(), controller.clone())
    }
}

impl Side for ModelControllerSide {
    type Out = Signals;
    type In = Signals;
    fn services(t: &Topics) -> ((String, String), (String, String)) {
        (
            (t.inputs(), t.inputs_event()),
            (t.signals(), t.signals_event()),
        )
    }
    fn sockets<T: Clone>(plant: &T, controller: &T) -> (T, T) {
        (controller.clone(), plant.clone())
    }
}

/// What runs on the link once it is open, whichever transport it is.
pub trait OnLink<Out, In> {
    type Output;
    fn on<L: Link<Out, In>>(self, link: L) -> Self::Output;
}

/// Opens `role`'s link on `transport` as side `S` of the run `topics` and runs `body` on it.
/// `lossless` (lockstep): Zenoh waits for a message that cannot leave at once rather than drop
/// it, since lockstep has one message in flight. Fails with the link's own error (IPC or link).
pub fn connect<S: Side, B: OnLink<S::Out, S::In>>(
    role: &str,
    transport: &Transport,
    topics: &Topics,
    ipc: &IpcOptions,
    lossless: bool,
    body: B,
) -> Result<B::Output, NodeError> {
    let ((out, out_event), (inbox, in_event)) = S::services(topics);
    match transport {
        Transport::Iceoryx2 => {
            // `_domain` outlives the node, which the link owns, and so the body.
            let (_domain, node) = join_domain(role, &topics.run_id.to_string(), ipc)?;
            let link =
                IpcLink::<S::Out, S::In>::open(node, (&out, &out_event), (&inbox, &in_event))?;
            Ok(body.on(link))
        }
        Transport::Udp { plant, controller } => {
            let (local, peer): (SocketAddr, SocketAddr) = S::sockets(plant, controller);
            Ok(body.on(SocketLink::<S::Out, S::In>::udp(local, peer)?))
        }
        Transport::Uds { plant, controller } => {
            let (local, peer): (PathBuf, PathBuf) = S::sockets(plant, controller);
            Ok(body.on(SocketLink::<S::Out, S::In>::uds(local, peer)?))
        }
        #[cfg(feature = "zenoh")]
        Transport::Zenoh(ends) => {
            let link = hil_link::zenoh_link::ZenohLink::<S::Out, S::In>::open(
                &ends.for_role(role),
                &out,
                &inbox,
                lossless,
            )?;
            Ok(body.on(link))
        }
        #[cfg(not(feature = "zenoh"))]
        Transport::Zenoh(_) => {
            let _ = lossless;
            Err(LinkError::ZenohNotBuilt.into())
        }
    }
}
