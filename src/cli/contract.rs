//! `hil contract`: what a controller in any language must match, read off the Rust types.

use std::fmt::Write as _;

use clap::Args;
use hil_link::contract::{Contract, Message};

use anyhow::Context;
use hil_link::signals::SignalNames;

use super::failure::{Failure, input, runtime};
use super::process_args::DomainArgs;

/// Print the contract a controller of any language signs: the State and RotorCommand byte by
/// byte with their type names, the flags, the topics and event services of the run, the service
/// settings and the iceoryx2 version (docs/contract.md says what each means and the protocol of
/// each sync mode).
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil contract --json                         # the default run's, as one JSON object\n  \
    hil contract --run-id demo --iox2-prefix demo_ --iox2-root /tmp/demo/ --json\n  \
    hil contract                                # the same, as tables\n  \
    hil contract --fmu pendulum.fmu --json      # and the signals of a run of this model")]
pub struct ContractArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Print one JSON object (what every language's mirror is tested against).
    #[arg(long)]
    pub json: bool,
    /// With --fmu: the signals of a run of this model (`signals`: their names in message order,
    /// the layout hash, the environment a controller is given).
    #[command(flatten)]
    pub fmu: super::fmu_args::FmuArgs,
    /// With --fmu: the plant rate the model would be stepped at (its step is checked against it).
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        requires = "fmu",
        allow_hyphen_values = true
    )]
    pub plant_rate: f64,
}

pub fn run(args: ContractArgs) -> Result<(), Failure> {
    let ipc = args.domain.ipc();
    ipc.config().map_err(input)?;
    let c = Contract::new(&args.domain.topics(), &ipc.prefix, ipc.root.as_deref());
    let signals = match &args.fmu.fmu {
        Some(fmu) => Some(signals(&args, fmu)?),
        None => None,
    };
    if args.json {
        let mut v = serde_json::to_value(&c).map_err(runtime)?;
        if let Some(s) = &signals {
            v["signals"] = serde_json::to_value(s).map_err(runtime)?;
        }
        super::stdout::json(&v)
    } else {
        let mut t = text(&c);
        if let Some(s) = &signals {
            let _ = writeln!(
                t,
                "\nsignals of {}: layout {:#018x}\n  HIL_MODEL_OUTPUTS={}\n  HIL_MODEL_INPUTS={}",
                s.model, s.layout, s.env.outputs, s.env.inputs
            );
        }
        super::stdout::print(&t)
    }
}

/// The signals of a model's run, as a controller learns them.
#[derive(Debug, serde::Serialize)]
struct RunSignals {
    model: String,
    outputs: Vec<String>,
    inputs: Vec<String>,
    /// FNV-1a 64 of the names (hil_link::signals::layout_hash), in every Signals.
    layout: u64,
    env: SignalsEnv,
}

#[derive(Debug, serde::Serialize)]
struct SignalsEnv {
    #[serde(rename = "HIL_MODEL_OUTPUTS")]
    outputs: String,
    #[serde(rename = "HIL_MODEL_INPUTS")]
    inputs: String,
}

fn signals(args: &ContractArgs, fmu: &std::path::Path) -> Result<RunSignals, Failure> {
    let dt = hil_loop::timing::Timing::new(args.plant_rate, args.plant_rate, 1.0)
        .map_err(input)?
        .dt();
    let model = hil_fmu::FmuModel::open(fmu, &args.fmu.options(dt))
        .context("--fmu")
        .map_err(input)?;
    let names = |v: &[hil_fmu::Signal]| v.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
    let n = SignalNames::new(names(model.outputs()), names(model.inputs())).map_err(input)?;
    Ok(RunSignals {
        model: model.description().model_name.clone(),
        layout: n.layout(),
        env: SignalsEnv {
            outputs: n.outputs().join(","),
            inputs: n.inputs().join(","),
        },
        outputs: n.outputs().to_vec(),
        inputs: n.inputs().to_vec(),
    })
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
        (&t.signals, "Signals", pub_sub(&c.services.signals)),
        (&t.signals_event, "event", event(&c.services.signals_event)),
        (&t.inputs, "Signals", pub_sub(&c.services.inputs)),
        (&t.inputs_event, "event", event(&c.services.inputs_event)),
    ] {
        let _ = writeln!(s, "  {name:<28} {kind:<12} {line}");
    }
    s
}
