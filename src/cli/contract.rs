//! `hil contract`: what a controller in any language must match, read off the Rust types.

use std::fmt::Write as _;

use clap::Args;
use hil_link::contract::{Contract, Message};

use super::failure::{Failure, input};
use super::process_args::DomainArgs;

/// Print the contract a controller of any language signs: the State and RotorCommand byte by
/// byte with their type names, the flags, the topics and event services of the run, the service
/// settings and the iceoryx2 version (docs/contract.md says what each means and the protocol of
/// each sync mode).
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil contract --json                         # the default run's, as one JSON object\n  \
    hil contract --run-id demo --iox2-prefix demo_ --iox2-root /tmp/demo/ --json\n  \
    hil contract                                # the same, as tables")]
pub struct ContractArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Print one JSON object (what every language's mirror is tested against).
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: ContractArgs) -> Result<(), Failure> {
    let ipc = args.domain.ipc();
    ipc.config().map_err(input)?;
    let c = Contract::new(&args.domain.topics(), &ipc.prefix, ipc.root.as_deref());
    if args.json {
        super::stdout::json(&c)
    } else {
        super::stdout::print(&text(&c))
    }
}

fn message(s: &mut String, name: &str, m: &Message) {
    let _ = writeln!(
        s,
        "\n{name}: type name `{}`, {} bytes, alignment {}",
        m.type_name, m.size, m.align
    );
    let _ = writeln!(
        s,
        "  {:>6}  {:<18} {:<4} {:>5}  unit",
        "offset", "field", "type", "count"
    );
    for f in &m.fields {
        let _ = writeln!(
            s,
            "  {:>6}  {:<18} {:<4} {:>5}  {}",
            f.offset, f.name, f.ty, f.count, f.unit
        );
    }
}

fn text(c: &Contract) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "hil contract: run `{}` in the iceoryx2 domain `{}` ({}), iceoryx2 {} exactly",
        c.domain.run_id,
        c.domain.iox2_prefix,
        c.domain
            .iox2_root
            .as_deref()
            .unwrap_or("iceoryx2's default folder"),
        c.iceoryx2
    );
    for (name, m) in &c.messages {
        message(&mut s, name, m);
    }
    let _ = writeln!(s, "\nflags");
    for (name, bit) in &c.flags {
        let _ = writeln!(s, "  {name:<12} {bit:#06x}");
    }
    let t = &c.topics;
    let pub_sub = |p: &hil_link::contract::PubSubSettings| {
        format!(
            "history {}, buffer {}, borrowed {}, publishers {}, subscribers {}, nodes {}, safe \
             overflow {}",
            p.history_size,
            p.subscriber_max_buffer_size,
            p.subscriber_max_borrowed_samples,
            p.max_publishers,
            p.max_subscribers,
            p.max_nodes,
            p.enable_safe_overflow
        )
    };
    let event = |e: &hil_link::contract::EventSettings| {
        format!(
            "notifiers {}, listeners {}, nodes {}, largest event id {}",
            e.max_notifiers, e.max_listeners, e.max_nodes, e.event_id_max_value
        )
    };
    let _ = writeln!(s, "\nservices");
    for (name, kind, line) in [
        (&t.state, "State", pub_sub(&c.services.state)),
        (&t.state_event, "event", event(&c.services.state_event)),
        (&t.rotor_cmd, "RotorCommand", pub_sub(&c.services.rotor_cmd)),
        (
            &t.rotor_cmd_event,
            "event",
            event(&c.services.rotor_cmd_event),
        ),
    ] {
        let _ = writeln!(s, "  {name:<28} {kind:<12} {line}");
    }
    s
}
