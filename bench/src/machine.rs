//! What the machine is, for the report: a figure means little without it.

use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpu_model: String,
    pub cores: usize,
    pub kernel: String,
    /// `/proc/sys/kernel/sched_rt_runtime_us` (-1: RT throttling off).
    pub sched_rt_runtime_us: Option<i64>,
    /// `/sys/devices/system/cpu/cpuidle/current_driver` (`none`: idle is plain HLT, and
    /// `/dev/cpu_dma_latency` has no effect).
    pub cpuidle_driver: String,
    /// The hypervisor, if `/proc/cpuinfo` names one.
    pub hypervisor: bool,
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
}

impl Machine {
    pub fn describe() -> Self {
        let cpuinfo = read("/proc/cpuinfo").unwrap_or_default();
        let cpu_model = cpuinfo
            .lines()
            .find_map(|l| {
                l.strip_prefix("model name")
                    .and_then(|r| r.split(':').nth(1))
            })
            .map_or_else(|| "unknown".to_owned(), |m| m.trim().to_owned());
        let hypervisor = cpuinfo
            .lines()
            .any(|l| l.starts_with("flags") && l.contains(" hypervisor"));
        Self {
            cpu_model,
            // Online CPUs of the machine, not the CPUs this thread may run on.
            cores: usize::try_from(unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) })
                .unwrap_or(1),
            kernel: read("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into()),
            sched_rt_runtime_us: read("/proc/sys/kernel/sched_rt_runtime_us")
                .and_then(|s| s.parse().ok()),
            cpuidle_driver: read("/sys/devices/system/cpu/cpuidle/current_driver")
                .unwrap_or_else(|| "unknown".into()),
            hypervisor,
        }
    }
}
