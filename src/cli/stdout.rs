//! What a subcommand prints on stdout, written so that a reader that went away (`| head -c 1`)
//! ends the output quietly instead of panicking as `println!` does on EPIPE. SIGPIPE stays
//! ignored (Rust's default): the processes use sockets, where EPIPE must stay an error.

use std::io::{ErrorKind, Write};

use anyhow::Context;

use super::failure::{Failure, runtime};

/// Writes `text` to stdout and flushes it; a closed stdout is not an error.
pub fn print(text: &str) -> Result<(), Failure> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != ErrorKind::BrokenPipe => Err(runtime(
            anyhow::Error::new(e).context("cannot write to stdout"),
        )),
        _ => Ok(()),
    }
}

/// [`print`] of `text` and a newline.
pub fn println(text: &str) -> Result<(), Failure> {
    print(&format!("{text}\n"))
}

/// [`println`] of `value` as pretty JSON.
pub fn json(value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value)
        .context("cannot write the report as JSON")
        .map_err(runtime)?;
    println(&text)
}
