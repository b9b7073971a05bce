//! Why a benchmark, or one of its cases, failed.

use std::path::PathBuf;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum BenchError {
    #[error(transparent)]
    Spawn(#[from] hil_supervisor::SupervisorError),
    #[error("case {case}: the {role} failed: {message}")]
    Case {
        case: String,
        role: String,
        message: String,
    },
    #[error("the floor measurement failed: {0}")]
    Floor(String),
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot draw {path}: {message}")]
    Plot { path: PathBuf, message: String },
}

impl BenchError {
    /// The error as a case's report says it (without the case's name, which the row has).
    pub fn in_case(&self) -> String {
        match self {
            BenchError::Case { role, message, .. } => format!("the {role} failed: {message}"),
            other => other.to_string(),
        }
    }
}
