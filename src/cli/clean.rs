//! `hil clean`: what the dead iceoryx2 nodes of one domain left behind.

use anyhow::anyhow;
use clap::Args;
use hil_link::ipc::{
    DEFAULT_PREFIX, IpcOptions, NodeInfo, domain_files, remove_domain_if_empty,
    remove_stale_resources,
};
use serde_json::json;

use super::failure::{Failure, input, runtime};
use super::process_args::iox2_root;

/// Remove the resources of the dead iceoryx2 nodes of one domain (processes killed before they
/// could clean up), then the domain's management segment once no node is left. A live node,
/// and so a live run, is never touched.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil clean                                   # the default domain (iox2_, /tmp/iceoryx2)\n  \
    hil clean --iox2-prefix hil_bench_          # what a killed `hil bench` left\n  \
    hil clean --iox2-prefix demo_ --iox2-root /tmp/demo/ --json")]
pub struct CleanArgs {
    /// iceoryx2 file prefix of the domain to clean.
    #[arg(long, default_value = DEFAULT_PREFIX, value_name = "PREFIX")]
    pub iox2_prefix: String,
    /// iceoryx2 folder of the domain (default: iceoryx2's own, /tmp/iceoryx2).
    #[arg(long, value_name = "DIR", value_parser = iox2_root)]
    pub iox2_root: Option<String>,
    /// Print only what was found and removed, as one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn node_json(n: &NodeInfo) -> serde_json::Value {
    json!({ "id": n.id, "name": n.name, "pid": n.pid, "executable": n.executable })
}

fn node_text(n: &NodeInfo) -> String {
    let name = if n.name.is_empty() { "?" } else { &n.name };
    match n.pid {
        Some(pid) => format!("{name} (pid {pid}, {})", n.executable),
        None => format!("{name} (id {})", n.id),
    }
}

pub fn run(args: CleanArgs) -> Result<(), Failure> {
    let ipc = IpcOptions {
        prefix: args.iox2_prefix.clone(),
        root: args.iox2_root.clone(),
    };
    let config = ipc.config().map_err(input)?;
    let before = domain_files(&config).len();
    let stale = remove_stale_resources(&config).map_err(runtime)?;
    // Only once no node is left, dead or alive: the segment holds every node's counter.
    let segment_removed = remove_domain_if_empty(&config).map_err(runtime)?;
    let left = domain_files(&config);
    let folder = config.global.root_path().to_string();
    // Files with no node left to own them: iceoryx2 does not know them, so they stay; only
    // someone who knows that no process of the domain runs may remove them.
    let orphans = stale.alive.is_empty() && stale.unknown == 0 && !left.is_empty();
    if args.json {
        let v = json!({
            "iox2_prefix": ipc.prefix,
            "iox2_root": folder,
            "alive_nodes": stale.alive.iter().map(node_json).collect::<Vec<_>>(),
            "dead_nodes": stale.dead.iter().map(|(n, removed)| {
                let mut v = node_json(n);
                v["removed"] = json!(removed);
                v
            }).collect::<Vec<_>>(),
            "unknown_nodes": stale.unknown,
            "removed": stale.removed,
            "failed": stale.failed,
            "domain_segment_removed": segment_removed,
            "files_before": before,
            "files_after": left.len(),
            "files_without_a_node": if orphans {
                left.iter().map(|p| p.display().to_string()).collect::<Vec<_>>()
            } else {
                Vec::new()
            },
        });
        super::stdout::json(&v)?;
    } else {
        let mut s = format!(
            "hil clean: domain `{}` in {folder}: {} dead node(s), {} alive\n",
            ipc.prefix,
            stale.dead.len(),
            stale.alive.len()
        );
        for (n, removed) in &stale.dead {
            let what = if *removed {
                "removed its resources"
            } else {
                "could NOT remove its resources"
            };
            s.push_str(&format!("  dead   {}: {what}\n", node_text(n)));
        }
        for n in &stale.alive {
            s.push_str(&format!("  alive  {}: left alone\n", node_text(n)));
        }
        if stale.unknown > 0 {
            s.push_str(&format!(
                "  {} node(s) iceoryx2 cannot tell alive or dead: left alone\n",
                stale.unknown
            ));
        }
        s.push_str(&format!(
            "  management segment: {}\n  files: {before} before, {} after\n",
            if segment_removed {
                "removed (no node left)"
            } else if stale.alive.is_empty() && stale.unknown == 0 {
                "none"
            } else {
                "kept (nodes are left)"
            },
            left.len()
        ));
        if orphans {
            s.push_str("  no node owns these files any more (iceoryx2 did not remove them):\n");
            for p in &left {
                s.push_str(&format!("    {}\n", p.display()));
            }
        }
        super::stdout::print(&s)?;
    }
    if stale.failed > 0 {
        return Err(runtime(anyhow!(
            "the resources of {} dead node(s) could not be removed (another user's?)",
            stale.failed
        )));
    }
    Ok(())
}
