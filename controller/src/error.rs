//! Why a law could not be designed: the one error of every law's design, so that the laws and
//! the type that dispatches to them both use it without importing each other.

use thiserror::Error;

use crate::config::ConfigError;
use crate::riccati::CareError;

/// Why a law could not be designed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DesignError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{what}: {source}")]
    Care {
        what: &'static str,
        source: CareError,
    },
    #[error(
        "the eigenvalues cannot be computed: a matrix entry is not finite, or the iteration did not converge"
    )]
    Eigenvalues,
}
