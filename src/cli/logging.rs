//! The human log: for people, on stderr; tools read the events.

/// The human log on stderr (`RUST_LOG`, default `info`, Zenoh's `warn`), colored on a terminal
/// only.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                // Zenoh's own `info` lines (sessions opened and closed) are not ours to show.
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}
