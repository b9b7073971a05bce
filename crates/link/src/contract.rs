//! The contract every controller signs, whatever its language: the two messages byte by byte,
//! their type names, the flags, the topics and their event services, the service settings and
//! the iceoryx2 version. It is read off the Rust types themselves (offsets by `offset_of!`, type
//! names by iceoryx2's `ZeroCopySend`), printed by `hil contract --json`, written out in
//! docs/contract.md, and every language's mirror (Python's `hilrig`, C's `hil.h`) is tested
//! against it.
//!
//! ```
//! use hil_link::contract::Contract;
//! use hil_link::topics::Topics;
//!
//! let c = Contract::new(&Topics::new("demo".parse().unwrap()), "iox2_", None);
//! assert_eq!(c.messages["State"].size, 176);
//! assert_eq!(c.messages["State"].type_name, "hil::State/v1");
//! assert_eq!(c.topics.state, "hil/demo/state");
//! ```

use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use crate::messages::{RotorCommand, State, flags};
use crate::signals::{MAX_SIGNALS, Signals};
use crate::topics::Topics;

/// The version of both messages' layout: the `/v1` of their type names, and the version a Zenoh
/// frame's header carries (a peer of another layout is refused, never read).
pub const CONTRACT_VERSION: u32 = 1;

/// Publishers a service admits: the process, a restarted one while the old is being cleaned,
/// and room for a bridge or a test's rogue publisher.
pub const MAX_PUBLISHERS: usize = 4;
/// Subscribers: the peer (ours or a foreign controller), `hil run`'s progress observer, and
/// monitors (a benchmark, a recorder, iceoryx2's `iox2 service hz`).
pub const MAX_SUBSCRIBERS: usize = 8;
/// Nodes: the plant, the controller, `hil run`, a restarted process not yet cleaned, monitors.
pub const MAX_NODES: usize = 16;
/// Room for a reader that wakes late; older samples are overwritten (the newest matters).
pub const BUFFER: usize = 16;
/// Samples a subscriber may hold at once (iceoryx2's default): a reader copies each out and
/// releases it at once.
pub const MAX_BORROWED: usize = 2;
/// The largest event id a notifier may send (iceoryx2's default; the rig sends the default id).
pub const EVENT_ID_MAX: usize = 255;

/// The iceoryx2 version of this build: a peer of another version is refused by iceoryx2.
pub fn iceoryx2_version() -> String {
    iceoryx2_bb_elementary::package_version::PackageVersion::get().to_string()
}

/// One field of a message: `count` values of `type` from byte `offset`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Field {
    pub name: &'static str,
    pub offset: usize,
    /// `u32`, `u64` or `f64`, little-endian as the host.
    #[serde(rename = "type")]
    pub ty: &'static str,
    pub count: usize,
    pub unit: &'static str,
}

impl Field {
    /// Bytes the field takes.
    pub fn size(&self) -> usize {
        self.count
            * match self.ty {
                "u32" => 4,
                _ => 8,
            }
    }
}

/// One message as it lies in shared memory.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Message {
    /// iceoryx2's payload type name: a peer's must be the same.
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<Field>,
}

/// The services of one run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ContractTopics {
    pub state: String,
    pub state_event: String,
    pub rotor_cmd: String,
    pub rotor_cmd_event: String,
    /// A model's run (docs/fmu.md): its outputs and its inputs, both Signals.
    pub signals: String,
    pub signals_event: String,
    pub inputs: String,
    pub inputs_event: String,
}

/// The settings of a publish-subscribe service; a peer that creates it first must create it
/// with these (and one that opens it must ask for no more).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct PubSubSettings {
    pub history_size: usize,
    pub subscriber_max_buffer_size: usize,
    pub subscriber_max_borrowed_samples: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    pub enable_safe_overflow: bool,
}

/// The settings of an event service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct EventSettings {
    pub max_notifiers: usize,
    pub max_listeners: usize,
    pub max_nodes: usize,
    pub event_id_max_value: usize,
}

/// The settings of every service, by topic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Services {
    pub state: PubSubSettings,
    pub rotor_cmd: PubSubSettings,
    pub state_event: EventSettings,
    pub rotor_cmd_event: EventSettings,
    pub signals: PubSubSettings,
    pub inputs: PubSubSettings,
    pub signals_event: EventSettings,
    pub inputs_event: EventSettings,
}

/// Where the run lives.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ContractDomain {
    pub run_id: String,
    pub iox2_prefix: String,
    /// The iceoryx2 folder; `null`: iceoryx2's own default.
    pub iox2_root: Option<String>,
}

/// Everything a peer must match. See the [module docs](self).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contract {
    pub iceoryx2: String,
    pub domain: ContractDomain,
    pub messages: BTreeMap<&'static str, Message>,
    pub flags: BTreeMap<&'static str, u32>,
    pub topics: ContractTopics,
    pub services: Services,
}

/// The settings of the publish-subscribe service `topic`: the State (a model's Signals) keeps its
/// last sample for a reader that joins (history 1); a command (a model's inputs) has no
/// history, an old one answers nothing.
pub fn pub_sub_settings(topic: &str) -> PubSubSettings {
    let measured = topic.ends_with("/state") || topic.ends_with("/signals");
    PubSubSettings {
        history_size: if measured { 1 } else { 0 },
        subscriber_max_buffer_size: BUFFER,
        subscriber_max_borrowed_samples: MAX_BORROWED,
        max_publishers: MAX_PUBLISHERS,
        max_subscribers: MAX_SUBSCRIBERS,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    }
}

/// The settings of every event service.
pub fn event_settings() -> EventSettings {
    EventSettings {
        max_notifiers: MAX_PUBLISHERS,
        max_listeners: MAX_SUBSCRIBERS,
        max_nodes: MAX_NODES,
        event_id_max_value: EVENT_ID_MAX,
    }
}

macro_rules! field {
    ($t:ty, $f:ident, $ty:literal, $count:expr, $unit:literal) => {
        Field {
            name: stringify!($f),
            offset: offset_of!($t, $f),
            ty: $ty,
            count: $count,
            unit: $unit,
        }
    };
}

/// The State's layout.
pub fn state_message() -> Message {
    Message {
        // Safety: type_name has no preconditions; it is unsafe only to implement.
        type_name: unsafe { <State as ZeroCopySend>::type_name() },
        size: size_of::<State>(),
        align: align_of::<State>(),
        fields: vec![
            field!(State, seq, "u64", 1, "1"),
            field!(State, session, "u64", 1, "1"),
            field!(State, step, "u64", 1, "1"),
            field!(State, sim_time, "f64", 1, "s"),
            field!(State, publish_ns, "u64", 1, "ns"),
            field!(State, flags, "u32", 1, "bits"),
            field!(State, _reserved, "u32", 1, "0"),
            field!(State, x, "f64", 12, "m, m/s, rad, rad/s"),
            field!(State, omega, "f64", 4, "rad/s"),
        ],
    }
}

/// The RotorCommand's layout.
pub fn rotor_command_message() -> Message {
    Message {
        // Safety: as above.
        type_name: unsafe { <RotorCommand as ZeroCopySend>::type_name() },
        size: size_of::<RotorCommand>(),
        align: align_of::<RotorCommand>(),
        fields: vec![
            field!(RotorCommand, seq, "u64", 1, "1"),
            field!(RotorCommand, session, "u64", 1, "1"),
            field!(RotorCommand, sim_time, "f64", 1, "s"),
            field!(RotorCommand, publish_ns, "u64", 1, "ns"),
            field!(RotorCommand, flags, "u32", 1, "bits"),
            field!(RotorCommand, _reserved, "u32", 1, "0"),
            field!(RotorCommand, omega, "f64", 4, "rad/s"),
            field!(RotorCommand, state_seq, "u64", 1, "1"),
            field!(RotorCommand, state_session, "u64", 1, "1"),
            field!(RotorCommand, state_publish_ns, "u64", 1, "ns"),
            field!(RotorCommand, compute_ns, "u64", 1, "ns"),
        ],
    }
}

/// The Signals' layout: a model's outputs or inputs, named by the run (docs/fmu.md).
pub fn signals_message() -> Message {
    Message {
        // Safety: as above.
        type_name: unsafe { <Signals as ZeroCopySend>::type_name() },
        size: size_of::<Signals>(),
        align: align_of::<Signals>(),
        fields: vec![
            field!(Signals, seq, "u64", 1, "1"),
            field!(Signals, session, "u64", 1, "1"),
            field!(Signals, step, "u64", 1, "1"),
            field!(Signals, sim_time, "f64", 1, "s"),
            field!(Signals, publish_ns, "u64", 1, "ns"),
            field!(Signals, flags, "u32", 1, "bits"),
            field!(Signals, count, "u32", 1, "1"),
            field!(Signals, layout, "u64", 1, "FNV-1a 64"),
            field!(Signals, answer_seq, "u64", 1, "1"),
            field!(Signals, answer_session, "u64", 1, "1"),
            field!(Signals, answer_publish_ns, "u64", 1, "ns"),
            field!(Signals, compute_ns, "u64", 1, "ns"),
            field!(Signals, values, "f64", MAX_SIGNALS, "the run's names"),
        ],
    }
}

/// The flags by name.
pub fn flag_table() -> BTreeMap<&'static str, u32> {
    BTreeMap::from([
        ("REQUEST", flags::REQUEST),
        ("END_OF_RUN", flags::END_OF_RUN),
        ("FAILSAFE", flags::FAILSAFE),
        ("LOCKSTEP", flags::LOCKSTEP),
        ("DIVERGED", flags::DIVERGED),
        ("INVALID", flags::INVALID),
        ("SATURATED", flags::SATURATED),
        ("STALE_INPUT", flags::STALE_INPUT),
    ])
}

impl Contract {
    /// The contract of the run `topics` in the iceoryx2 domain of `iox2_prefix` (and
    /// `iox2_root`, where the run has its own folder).
    pub fn new(topics: &Topics, iox2_prefix: &str, iox2_root: Option<&str>) -> Self {
        let t = ContractTopics {
            state: topics.state(),
            state_event: topics.state_event(),
            rotor_cmd: topics.rotor_cmd(),
            rotor_cmd_event: topics.rotor_cmd_event(),
            signals: topics.signals(),
            signals_event: topics.signals_event(),
            inputs: topics.inputs(),
            inputs_event: topics.inputs_event(),
        };
        Self {
            iceoryx2: iceoryx2_version(),
            domain: ContractDomain {
                run_id: topics.run_id.to_string(),
                iox2_prefix: iox2_prefix.to_owned(),
                iox2_root: iox2_root.map(str::to_owned),
            },
            messages: BTreeMap::from([
                ("State", state_message()),
                ("RotorCommand", rotor_command_message()),
                ("Signals", signals_message()),
            ]),
            flags: flag_table(),
            services: Services {
                state: pub_sub_settings(&t.state),
                rotor_cmd: pub_sub_settings(&t.rotor_cmd),
                state_event: event_settings(),
                rotor_cmd_event: event_settings(),
                signals: pub_sub_settings(&t.signals),
                inputs: pub_sub_settings(&t.inputs),
                signals_event: event_settings(),
                inputs_event: event_settings(),
            },
            topics: t,
        }
    }
}

/// A payload type as a service holds it, or as a peer offers it: what a mismatch names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PayloadType {
    pub type_name: String,
    pub size: usize,
    pub align: usize,
}

impl std::fmt::Display for PayloadType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "`{}`, {} bytes, alignment {}",
            self.type_name, self.size, self.align
        )
    }
}

impl Message {
    pub fn payload_type(&self) -> PayloadType {
        PayloadType {
            type_name: self.type_name.to_owned(),
            size: self.size,
            align: self.align,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fields, in order, cover the message exactly: no gap, no overlap, nothing left out.
    fn assert_tiles(m: &Message) {
        let mut at = 0;
        for f in &m.fields {
            assert_eq!(
                f.offset, at,
                "{}: `{}` is not where it should be",
                m.type_name, f.name
            );
            at += f.size();
        }
        assert_eq!(
            at, m.size,
            "{}: the fields do not fill the message",
            m.type_name
        );
        assert_eq!(m.align, 8);
    }

    #[test]
    fn the_contract_s_fields_cover_each_message_exactly_with_no_padding() {
        assert_tiles(&state_message());
        assert_tiles(&rotor_command_message());
        assert_tiles(&signals_message());
        assert_eq!(signals_message().size, 472);
        assert_eq!(state_message().size, 176);
        assert_eq!(rotor_command_message().size, 104);
    }

    #[test]
    fn the_contract_version_is_the_one_the_type_names_carry() {
        let v = format!("/v{CONTRACT_VERSION}");
        // Safety: type_name only reads the names given by the derive.
        unsafe {
            assert!(<State as ZeroCopySend>::type_name().ends_with(&v));
            assert!(<RotorCommand as ZeroCopySend>::type_name().ends_with(&v));
        }
    }

    #[test]
    fn the_contract_names_the_versioned_type_names_and_this_build_s_iceoryx2() {
        let c = Contract::new(&Topics::new("x".parse().unwrap()), "iox2_", None);
        assert_eq!(c.messages["State"].type_name, "hil::State/v1");
        assert_eq!(c.messages["RotorCommand"].type_name, "hil::RotorCommand/v1");
        assert_eq!(c.iceoryx2, "0.10.0");
        assert_eq!(c.flags["REQUEST"], 1);
        assert_eq!(c.services.state.history_size, 1);
        assert_eq!(c.services.rotor_cmd.history_size, 0);
        let json = serde_json::to_value(&c).unwrap();
        assert_eq!(json["messages"]["State"]["fields"][7]["name"], "x");
        assert_eq!(json["messages"]["State"]["fields"][7]["type"], "f64");
        assert_eq!(json["messages"]["State"]["fields"][7]["offset"], 48);
        assert_eq!(json["messages"]["State"]["fields"][7]["count"], 12);
    }
}
