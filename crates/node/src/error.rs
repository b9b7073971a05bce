//! The failures every node shares (its link, real time, its pacer, its record), once, and a
//! node's own error enum made to carry them in one variant.
//!
//! A node's error enum has a variant `Node(NodeError)` beside its own; [`node_error!`] gives it
//! `?` on every shared failure and says whether it broke the message contract (for the exit
//! code):
//!
//! ```
//! use hil_node::error::NodeError;
//!
//! #[derive(Debug, thiserror::Error)]
//! enum MyNodeError {
//!     #[error(transparent)]
//!     Node(NodeError),
//!     #[error("the peer never came")]
//!     NoPeer,
//! }
//! hil_node::node_error!(MyNodeError);
//!
//! fn pace() -> Result<(), MyNodeError> {
//!     // A period of 0 is refused by the pacer: `?` carries it as the node's failure.
//!     let cfg = hil_loop::pacer::PacerConfig::new(0, hil_loop::pacer::WaitStrategy::Sleep);
//!     hil_loop::pacer::Pacer::new(cfg)?;
//!     Ok(())
//! }
//! assert!(matches!(pace(), Err(MyNodeError::Node(NodeError::Pacer(_)))));
//! ```

use thiserror::Error;

/// The shared failures' types, for [`node_error!`] in crates that do not import them all.
#[doc(hidden)]
pub mod sources {
    pub use hil_link::ipc::{ContractBreach, IpcError};
    pub use hil_link::link::LinkError;
    pub use hil_loop::pacer::PacerError;
    pub use hil_loop::rt::RtError;
    pub use hil_record::runlog::RunLogError;
}
use sources::*;

/// What may fail in any node, whatever it steps.
#[derive(Debug, Error)]
pub enum NodeError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Rt(#[from] RtError),
    #[error(transparent)]
    Pacer(#[from] PacerError),
    #[error(transparent)]
    Log(#[from] RunLogError),
}

impl ContractBreach for NodeError {
    fn breaks_contract(&self) -> bool {
        match self {
            NodeError::Ipc(e) => e.breaks_contract(),
            NodeError::Link(e) => e.breaks_contract(),
            _ => false,
        }
    }
}

/// Gives a node's error enum, which has a variant `Node(NodeError)`, `From` every shared
/// failure (through [`NodeError`]) and [`ContractBreach`] (only a shared failure can break the
/// contract).
#[macro_export]
macro_rules! node_error {
    ($error:ty) => {
        $crate::node_error!(@from $error:
            $crate::error::NodeError,
            $crate::error::sources::IpcError,
            $crate::error::sources::LinkError,
            $crate::error::sources::RtError,
            $crate::error::sources::PacerError,
            $crate::error::sources::RunLogError
        );
        impl $crate::error::sources::ContractBreach for $error {
            fn breaks_contract(&self) -> bool {
                match self {
                    Self::Node(e) => $crate::error::sources::ContractBreach::breaks_contract(e),
                    #[allow(unreachable_patterns)]
                    _ => false,
                }
            }
        }
    };
    (@from $error:ty: $($source:ty),*) => {
        $(impl From<$source> for $error {
            fn from(e: $source) -> Self {
                Self::Node(e.into())
            }
        })*
    };
}
