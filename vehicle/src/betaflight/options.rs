//! What a flight with Betaflight is given beyond the vehicle's options.

use std::time::Duration;

use super::pilot::PilotSpec;

/// What the Betaflight protocol needs beyond the vehicle's options.
#[derive(Debug, Clone)]
pub struct BetaflightOptions {
    pub pilot: PilotSpec,
    /// No motor packet for this long: Betaflight is lost.
    pub cmd_timeout: Duration,
}
