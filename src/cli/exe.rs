//! The `hil` binary, for the subcommands that start more of it.

use std::path::PathBuf;

/// This very binary: `/proc/self/exe`, which still runs it when the file was replaced or
/// deleted meanwhile (a rebuild during a soak), else its path.
pub fn hil_exe() -> std::io::Result<PathBuf> {
    let proc_exe = PathBuf::from("/proc/self/exe");
    if proc_exe.exists() {
        Ok(proc_exe)
    } else {
        std::env::current_exe()
    }
}
