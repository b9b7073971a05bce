//! How a failure becomes a message and an exit code: bad input (2) or a failure while running
//! (1).

use std::process::ExitCode;

/// A failed command: bad input (exit 2, like a usage error) or a failure while running (exit 1),
/// or a run that ended early for a reason of its own (exit 1, its `ended` record says `how`).
#[derive(Debug)]
pub enum Failure {
    Input(anyhow::Error),
    Runtime(anyhow::Error),
    Ended { how: String, error: anyhow::Error },
}

impl Failure {
    /// The message `report` prints, without `error: `.
    pub fn message(&self) -> String {
        match self {
            Failure::Input(e) | Failure::Runtime(e) | Failure::Ended { error: e, .. } => chain(e),
        }
    }

    /// How the run ended, for its `ended` record.
    pub fn how(&self) -> &str {
        match self {
            Failure::Ended { how, .. } => how,
            _ => "error",
        }
    }

    pub fn report(self) -> ExitCode {
        let (err, code) = match self {
            Failure::Input(e) => (e, 2),
            Failure::Runtime(e) | Failure::Ended { error: e, .. } => (e, 1),
        };
        eprintln!("error: {}", chain(&err));
        ExitCode::from(code)
    }
}

/// The error and its causes, `: `-joined like anyhow's `{:#}`, less each cause that the text so
/// far already ends with (an error whose message quotes its source, as `"{what}: {source}"`).
fn chain(err: &anyhow::Error) -> String {
    let mut text = err.to_string();
    for cause in err.chain().skip(1) {
        let cause = cause.to_string();
        if !text.ends_with(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

/// Marks an error as bad input.
pub fn input(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Input(e.into())
}

/// Marks an error as a failure while running.
pub fn runtime(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Runtime(e.into())
}

/// A process node's error: a service a peer made against the contract is bad input (exit 2);
/// anything else a failure while running.
pub fn node_failure<E>(e: E) -> Failure
where
    E: std::error::Error + Send + Sync + 'static + hil_link::ipc::ContractBreach,
{
    if e.breaks_contract() {
        input(e)
    } else {
        runtime(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_quoted_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        #[derive(Debug, thiserror::Error)]
        #[error("cannot read x: {source}")]
        struct Quoting {
            source: std::io::Error,
        }
        let err = anyhow::Error::new(Quoting { source: io }).context("--config x");
        assert_eq!(chain(&err), "--config x: cannot read x: gone");
    }
}
