//! The FMU's own messages (its logger callback) go to the human log; the last error it logged
//! is kept to name in the error of the call that failed.

use std::sync::Mutex;

use fmi_rs::fmi2::log::Logger as Logger2;
use fmi_rs::fmi2::types::fmi2Status;
use fmi_rs::fmi3::log::Logger as Logger3;
use fmi_rs::fmi3::types::fmi3Status;

/// Forwards an FMU's messages to `tracing` under the target `fmu`.
#[derive(Debug, Default)]
pub struct FmuLogger {
    // Locked only when the FMU logs, which a healthy step does not.
    last_error: Mutex<Option<String>>,
}

impl FmuLogger {
    /// The last error message the FMU logged, taken (`""` if none), as `: message`.
    pub fn take_error(&self) -> String {
        let mut guard = self.last_error.lock().unwrap_or_else(|e| e.into_inner());
        guard.take().map(|m| format!(": {m}")).unwrap_or_default()
    }

    fn message(&self, error: bool, warning: bool, category: &str, message: &str) {
        let message = message.trim_end();
        if error {
            // Said once more in the error of the call that failed, which is where it counts.
            tracing::warn!(target: "fmu", category, "{message}");
            let mut guard = self.last_error.lock().unwrap_or_else(|e| e.into_inner());
            *guard = Some(message.to_owned());
        } else if warning {
            tracing::warn!(target: "fmu", category, "{message}");
        } else {
            tracing::debug!(target: "fmu", category, "{message}");
        }
    }
}

impl Logger2 for FmuLogger {
    fn log_call(&self, _status: fmi2Status, message: &str) {
        tracing::trace!(target: "fmu", "{message}");
    }
    fn log_message(&self, status: fmi2Status, category: &str, message: &str) {
        let error = matches!(status, fmi2Status::Error | fmi2Status::Fatal);
        self.message(error, status == fmi2Status::Warning, category, message);
    }
}

impl Logger3 for FmuLogger {
    fn log_call(&self, _status: fmi3Status, message: &str) {
        tracing::trace!(target: "fmu", "{message}");
    }
    fn log_message(&self, status: fmi3Status, category: &str, message: &str) {
        let error = matches!(status, fmi3Status::Error | fmi3Status::Fatal);
        self.message(error, status == fmi3Status::Warning, category, message);
    }
}
