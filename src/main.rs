//! `hil`: the command line of the quadrotor HIL framework.

mod cli;

/// Counts the allocations of the real-time loops (they report it; the answer must be 0).
#[global_allocator]
static ALLOC: hil_common::alloc_count::CountingAllocator =
    hil_common::alloc_count::CountingAllocator;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => failure.report(),
    }
}
