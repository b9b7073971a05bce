//! A process of the rig run with its events output open, ended by a record of how it ended.

use super::failure::Failure;
use super::process_args::EventsArgs;

/// Runs a process of the rig with its events output open, and ends that output with a record
/// of how the run ended (or the error it failed with), for whoever supervises it.
pub(crate) fn run(
    role: &'static str,
    events: &EventsArgs,
    run: impl FnOnce() -> Result<String, Failure>,
) -> Result<(), Failure> {
    events.open(role)?;
    match run() {
        Ok(how) => {
            hil_record::events::record_end(&how, None);
            Ok(())
        }
        Err(f) => {
            hil_record::events::record_end(f.how(), Some(f.message()));
            Err(f)
        }
    }
}
