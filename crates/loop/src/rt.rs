//! Real-time setup of the calling thread: each setting optional, each reported, none fatal.
//!
//! [`apply`] tries every setting an [`RtRequest`] asks for (CPU pinning, `SCHED_FIFO`,
//! `mlockall`, timer slack, `/dev/cpu_dma_latency`, stack pre-faulting) and returns an
//! [`RtGrant`] saying, for each, whether it was granted and why not. A refused setting (say,
//! `SCHED_FIFO` without `CAP_SYS_NICE`) leaves the loop running, only less deterministically, so
//! it is a warning, not an error. The one request refused outright is spinning under
//! `SCHED_FIFO` while the kernel's RT throttling is on: see [`RtError`].
//!
//! Thread-level settings (pinning, `SCHED_FIFO`, timer slack, stack) apply to the thread that
//! calls [`apply`], so call it from the loop's own thread; `mlockall` and the DMA latency
//! constraint apply to the whole process.
//!
//! ```
//! use hil_loop::rt::{apply, RtRequest};
//!
//! # fn main() -> Result<(), hil_loop::rt::RtError> {
//! let req = RtRequest {
//!     timer_slack_ns: Some(1_000),
//!     prefault_stack_bytes: 64 * 1024,
//!     ..Default::default()
//! };
//! let grant = apply(&req)?; // keep `grant` alive as long as the loop runs
//! grant.log(); // "rt: timer slack 1000 ns: granted (...)" ...
//! assert_eq!(grant.items.len(), 2); // only what was requested is reported
//! # Ok(())
//! # }
//! ```

use std::fs::File;
use std::io::Write;

use serde::{Deserialize, Serialize};

use crate::pacer::WaitStrategy;

/// The sysctl holding the RT throttling budget (µs of RT run time per `sched_rt_period_us`).
const RT_RUNTIME_PATH: &str = "/proc/sys/kernel/sched_rt_runtime_us";
const CPU_DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// Most stack [`apply`] pre-faults: 1 MiB, half of a spawned Rust thread's default 2 MiB stack.
pub const MAX_PREFAULT_STACK_BYTES: usize = 1024 * 1024;

/// What to set up for the calling thread. `Default` requests nothing.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtRequest {
    /// Pin the calling thread to this CPU.
    pub cpu: Option<usize>,
    /// Run the calling thread under `SCHED_FIFO` at this priority (1..=99).
    pub rt_priority: Option<i32>,
    /// `rt_priority` was not asked for by name but chosen by default (`--rt-priority auto`):
    /// a refusal is then the expected outcome of an unprivileged process, told at `info`.
    pub rt_priority_auto: bool,
    /// Lock all current and future memory of the process (`MCL_CURRENT | MCL_FUTURE`), so the
    /// loop never waits for a page fault. Needs root/`CAP_IPC_LOCK` or a large enough
    /// `RLIMIT_MEMLOCK`.
    pub mlockall: bool,
    /// Timer slack of the calling thread, ns (how late the kernel may fire its timers).
    pub timer_slack_ns: Option<u64>,
    /// Hold `/dev/cpu_dma_latency` at this many µs (0: keep the cores out of deep C-states).
    pub cpu_dma_latency_us: Option<i32>,
    /// Touch this much of the calling thread's stack now (capped at 1 MiB), so the loop does not
    /// page-fault on it later.
    pub prefault_stack_bytes: usize,
    /// The loop's wait strategy: spinning under `SCHED_FIFO` needs RT throttling off.
    pub wait: WaitStrategy,
}

/// The one request [`apply`] refuses outright.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RtError {
    /// A spinning `SCHED_FIFO` thread never yields, so RT throttling stops it for the rest of
    /// every RT period: a guaranteed stall, worse than not being real-time at all.
    #[error(
        "refusing to spin under SCHED_FIFO while RT throttling is on \
         (kernel.sched_rt_runtime_us = {runtime_us}): the kernel would stop the spinning thread \
         for the rest of every RT period, a 50 ms stall every second by default; lift the limit \
         with `sysctl kernel.sched_rt_runtime_us=-1`, or use `--wait hybrid`"
    )]
    SpinUnderFifoWithThrottling {
        /// The RT budget read from `/proc/sys/kernel/sched_rt_runtime_us`.
        runtime_us: i64,
    },
}

/// The outcome of one requested setting.
#[derive(Debug, Clone, Serialize)]
pub struct RtItem {
    /// Which setting: `cpu`, `SCHED_FIFO`, `mlockall`, `timer slack`, `cpu_dma_latency`,
    /// `stack prefault`.
    pub setting: &'static str,
    /// The requested value, as text.
    pub requested: String,
    /// Whether it took effect.
    pub granted: bool,
    /// What was done, or why it was refused.
    pub detail: String,
    /// Asked for by default, not by name (`--rt-priority auto`).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub auto: bool,
}

/// What [`apply`] obtained. Keep it alive while the loop runs: it holds the
/// `/dev/cpu_dma_latency` constraint, released when the grant is dropped.
#[derive(Debug)]
pub struct RtGrant {
    /// One entry per requested setting, in the order they were applied.
    pub items: Vec<RtItem>,
    /// The open `/dev/cpu_dma_latency`: the kernel keeps the constraint while it is open.
    dma_latency: Option<File>,
}

impl RtGrant {
    /// Logs each item once: `info` if granted or chosen by default, `warn` if asked for by name
    /// and refused.
    pub fn log(&self) {
        for item in &self.items {
            if item.granted || item.auto {
                tracing::info!(
                    "rt: {} {}: granted ({})",
                    item.setting,
                    item.requested,
                    item.detail
                );
            } else {
                tracing::warn!(
                    "rt: {} {}: refused ({})",
                    item.setting,
                    item.requested,
                    item.detail
                );
            }
        }
    }

    /// Whether every requested setting was granted (true if nothing was requested).
    pub fn all_granted(&self) -> bool {
        self.items.iter().all(|i| i.granted)
    }

    /// The item for `setting`, if it was requested.
    pub fn item(&self, setting: &str) -> Option<&RtItem> {
        self.items.iter().find(|i| i.setting == setting)
    }

    /// Whether the `/dev/cpu_dma_latency` constraint is being held.
    pub fn holds_cpu_dma_latency(&self) -> bool {
        self.dma_latency.is_some()
    }
}

/// The RT throttling budget, `/proc/sys/kernel/sched_rt_runtime_us` (-1: unlimited), or `None`
/// if it cannot be read.
pub fn rt_throttling_runtime_us() -> Option<i64> {
    std::fs::read_to_string(RT_RUNTIME_PATH)
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// Whether RT throttling is known to be on (the budget reads as anything but -1).
pub fn rt_throttling_enabled() -> bool {
    rt_throttling_runtime_us().is_some_and(|us| us != -1)
}

/// Applies `req` to the calling thread (and process, for `mlockall` and the DMA latency).
///
/// Every refusal is reported in the returned [`RtGrant`]; the only error is
/// [`RtError::SpinUnderFifoWithThrottling`], checked before anything is changed.
pub fn apply(req: &RtRequest) -> Result<RtGrant, RtError> {
    let runtime_us = rt_throttling_runtime_us();
    if req.wait == WaitStrategy::Spin
        && req.rt_priority.is_some()
        && let Some(runtime_us) = runtime_us.filter(|&us| us != -1)
    {
        return Err(RtError::SpinUnderFifoWithThrottling { runtime_us });
    }

    let mut grant = RtGrant {
        items: Vec::new(),
        dma_latency: None,
    };
    if let Some(cpu) = req.cpu {
        grant.items.push(pin_to_cpu(cpu));
    }
    // Lock memory before pre-faulting, so the touched stack pages stay resident.
    if req.mlockall {
        grant.items.push(lock_memory());
    }
    if let Some(ns) = req.timer_slack_ns {
        grant.items.push(set_timer_slack(ns));
    }
    if let Some(us) = req.cpu_dma_latency_us {
        let (item, file) = hold_cpu_dma_latency(us);
        grant.items.push(item);
        grant.dma_latency = file;
    }
    if req.prefault_stack_bytes > 0 {
        grant.items.push(prefault_stack(req.prefault_stack_bytes));
    }
    // Last, so the setup above runs at normal priority rather than starving the other core's
    // work on a small machine.
    if let Some(prio) = req.rt_priority {
        let mut item = set_fifo(prio);
        item.auto = req.rt_priority_auto;
        if item.auto && !item.granted {
            item.detail.push_str(
                " (--rt-priority auto: SCHED_FIFO needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO; \
                 the loop runs at normal priority)",
            );
        }
        if req.wait == WaitStrategy::Spin && runtime_us.is_none() {
            item.detail
                .push_str("; RT throttling state unknown (sched_rt_runtime_us unreadable)");
        }
        grant.items.push(item);
    }
    Ok(grant)
}

fn pin_to_cpu(cpu: usize) -> RtItem {
    let available: Vec<usize> = core_affinity::get_core_ids()
        .map(|ids| ids.into_iter().map(|c| c.id).collect())
        .unwrap_or_default();
    let refused = |detail: String| RtItem {
        setting: "cpu",
        requested: cpu.to_string(),
        granted: false,
        detail,
        auto: false,
    };
    // core_affinity indexes a fixed-size cpu_set_t and panics beyond it.
    if cpu >= libc::CPU_SETSIZE as usize {
        let max = libc::CPU_SETSIZE;
        return refused(format!(
            "core {cpu} is beyond the {max} a cpu_set_t can name; \
             this thread may use cores {available:?}"
        ));
    }
    // Try even if `cpu` is not in this thread's current mask: a thread pinned earlier (or one
    // spawned by it) only lists its current core, yet may move to any core of its cpuset.
    if core_affinity::set_for_current(core_affinity::CoreId { id: cpu }) {
        RtItem {
            setting: "cpu",
            requested: cpu.to_string(),
            granted: true,
            detail: format!("pinned to core {cpu}"),
            auto: false,
        }
    } else {
        // set_for_current returns right after sched_setaffinity, so errno is still its own.
        let err = last_errno();
        refused(format!(
            "core {cpu} is not available: this thread may use cores {available:?} ({})",
            errno_text(err)
        ))
    }
}

fn set_fifo(prio: i32) -> RtItem {
    let param = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: `param` is a valid sched_param. pid 0 is the calling thread on Linux.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    let (granted, detail) = if rc == 0 {
        (true, "calling thread is SCHED_FIFO".to_owned())
    } else {
        (false, errno_text(last_errno()))
    };
    RtItem {
        setting: "SCHED_FIFO",
        requested: prio.to_string(),
        granted,
        detail,
        auto: false,
    }
}

fn lock_memory() -> RtItem {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    let (granted, detail) = if rc == 0 {
        (true, "current and future pages locked in RAM".to_owned())
    } else {
        (false, errno_text(last_errno()))
    };
    RtItem {
        setting: "mlockall",
        requested: "MCL_CURRENT|MCL_FUTURE".to_owned(),
        granted,
        detail,
        auto: false,
    }
}

fn set_timer_slack(ns: u64) -> RtItem {
    // PR_SET_TIMERSLACK with 0 means "back to the default", not "no slack": 1 ns is the least.
    let value = ns.max(1);
    // SAFETY: PR_SET_TIMERSLACK / PR_GET_TIMERSLACK take plain integers.
    let rc = unsafe {
        libc::prctl(
            libc::PR_SET_TIMERSLACK,
            value as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
        )
    };
    let (granted, detail) = if rc == 0 {
        // SAFETY: as above; the slack is the return value.
        let now = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
        let mut detail = format!("timer slack now {now} ns");
        if ns == 0 {
            detail.push_str(" (0 would restore the default, so 1 ns was set)");
        }
        detail.push_str("; SCHED_FIFO threads have no slack anyway");
        (true, detail)
    } else {
        (false, errno_text(last_errno()))
    };
    RtItem {
        setting: "timer slack",
        requested: format!("{ns} ns"),
        granted,
        detail,
        auto: false,
    }
}

fn hold_cpu_dma_latency(us: i32) -> (RtItem, Option<File>) {
    let requested = format!("{us} us");
    // The kernel takes a negative value without complaint; it means nothing, so refuse it here.
    if us < 0 {
        let item = RtItem {
            setting: "cpu_dma_latency",
            requested,
            granted: false,
            detail: "a latency cannot be negative".to_owned(),
            auto: false,
        };
        return (item, None);
    }
    let opened = std::fs::OpenOptions::new()
        .write(true)
        .open(CPU_DMA_LATENCY_PATH)
        // The kernel reads the value as a native-endian s32 (or as hex text).
        .and_then(|mut f| f.write_all(&us.to_ne_bytes()).map(|()| f));
    match opened {
        Ok(file) => (
            RtItem {
                setting: "cpu_dma_latency",
                requested,
                granted: true,
                detail: format!("{CPU_DMA_LATENCY_PATH} held at {us} us while the grant lives"),
                auto: false,
            },
            Some(file),
        ),
        Err(e) => (
            RtItem {
                setting: "cpu_dma_latency",
                requested,
                granted: false,
                detail: format!("{CPU_DMA_LATENCY_PATH}: {}", io_error_text(&e)),
                auto: false,
            },
            None,
        ),
    }
}

fn prefault_stack(bytes: usize) -> RtItem {
    // Whole pages are touched: round up to the chunk size (the cap is a multiple of it).
    let touched = bytes.min(MAX_PREFAULT_STACK_BYTES).div_ceil(STACK_CHUNK) * STACK_CHUNK;
    touch_stack(touched);
    let mut detail = format!("touched {touched} bytes of stack");
    if bytes > MAX_PREFAULT_STACK_BYTES {
        detail.push_str(&format!(" (capped at {MAX_PREFAULT_STACK_BYTES})"));
    }
    RtItem {
        setting: "stack prefault",
        requested: format!("{bytes} bytes"),
        granted: true,
        detail,
        auto: false,
    }
}

/// Bytes of stack each [`touch_stack`] frame writes: one page.
const STACK_CHUNK: usize = 4096;

/// Writes `bytes` of stack below the caller's frame, one page-sized frame per recursion, so the
/// pages are contiguous and no single frame is large enough to jump a guard page.
#[inline(never)]
fn touch_stack(bytes: usize) -> u8 {
    let mut buf = [0u8; STACK_CHUNK];
    // black_box: the compiler must assume the zeroed buffer is used, so it writes it.
    std::hint::black_box(&mut buf);
    if bytes <= STACK_CHUNK {
        return buf[0];
    }
    // Using `buf` after the call keeps this frame alive (no tail call).
    let deeper = touch_stack(bytes - STACK_CHUNK);
    std::hint::black_box(buf[STACK_CHUNK - 1]).wrapping_add(deeper)
}

fn last_errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

/// `EPERM: Operation not permitted`.
fn errno_text(errno: i32) -> String {
    let text = std::io::Error::from_raw_os_error(errno).to_string();
    // std appends " (os error N)"; the name in front says the same, better.
    let desc = text
        .rfind(" (os error ")
        .map_or(text.as_str(), |at| &text[..at]);
    match errno_name(errno) {
        Some(name) => format!("{name}: {desc}"),
        None => format!("errno {errno}: {desc}"),
    }
}

/// [`errno_text`] for an OS error, the error's own text otherwise.
fn io_error_text(e: &std::io::Error) -> String {
    e.raw_os_error().map_or_else(|| e.to_string(), errno_text)
}

fn errno_name(errno: i32) -> Option<&'static str> {
    Some(match errno {
        libc::EPERM => "EPERM",
        libc::ENOENT => "ENOENT",
        libc::ESRCH => "ESRCH",
        libc::EINTR => "EINTR",
        libc::EIO => "EIO",
        libc::ENXIO => "ENXIO",
        libc::EAGAIN => "EAGAIN",
        libc::ENOMEM => "ENOMEM",
        libc::EACCES => "EACCES",
        libc::EFAULT => "EFAULT",
        libc::EBUSY => "EBUSY",
        libc::ENODEV => "ENODEV",
        libc::EINVAL => "EINVAL",
        libc::EROFS => "EROFS",
        libc::ENOSYS => "ENOSYS",
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `f` on a fresh thread, so thread settings (pinning, SCHED_FIFO, slack) end with it
    /// instead of staying on the test harness's thread.
    fn on_own_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
        match std::thread::spawn(f).join() {
            Ok(v) => v,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }

    #[test]
    fn an_empty_request_grants_nothing_and_fails_nothing() {
        let grant = apply(&RtRequest::default()).expect("nothing requested, nothing refused");
        assert!(grant.items.is_empty());
        assert!(grant.all_granted());
        assert!(!grant.holds_cpu_dma_latency());
        grant.log();
    }

    #[test]
    fn pinning_to_an_existing_core_is_granted() {
        let cores: Vec<usize> = core_affinity::get_core_ids()
            .map(|ids| ids.into_iter().map(|c| c.id).collect())
            .unwrap_or_default();
        for core in cores {
            let grant = on_own_thread(move || {
                apply(&RtRequest {
                    cpu: Some(core),
                    ..Default::default()
                })
            })
            .expect("pinning is never fatal");
            let item = grant.item("cpu").expect("the pin is reported");
            assert!(item.granted, "{item:?}");
            assert_eq!(item.requested, core.to_string());
        }
    }

    #[test]
    fn pinning_to_a_missing_core_is_refused_with_a_detail_not_an_error() {
        for core in [999, 1_000_000] {
            let grant = on_own_thread(move || {
                apply(&RtRequest {
                    cpu: Some(core),
                    ..Default::default()
                })
            })
            .expect("a refused pin is not an error");
            assert_eq!(grant.items.len(), 1);
            let item = &grant.items[0];
            assert_eq!(item.setting, "cpu");
            assert!(!item.granted);
            assert!(item.detail.contains(&core.to_string()), "{}", item.detail);
            assert!(!grant.all_granted());
        }
    }

    #[test]
    fn spinning_under_fifo_is_refused_while_rt_throttling_is_on() {
        let req = RtRequest {
            rt_priority: Some(10),
            wait: WaitStrategy::Spin,
            ..Default::default()
        };
        let enabled = rt_throttling_enabled();
        let result = on_own_thread(move || apply(&req));
        if enabled {
            let err = result.expect_err("spin + SCHED_FIFO + throttling is refused");
            let RtError::SpinUnderFifoWithThrottling { runtime_us } = err.clone();
            assert_eq!(Some(runtime_us), rt_throttling_runtime_us());
            let msg = err.to_string();
            assert!(msg.contains("sched_rt_runtime_us=-1"), "{msg}");
            assert!(msg.contains("--wait hybrid"), "{msg}");
        } else {
            let grant = result.expect("without throttling, spinning under SCHED_FIFO is allowed");
            assert!(grant.item("SCHED_FIFO").is_some());
        }
    }

    #[test]
    fn fifo_with_hybrid_waiting_is_attempted_and_reported() {
        let grant = on_own_thread(|| {
            apply(&RtRequest {
                rt_priority: Some(10),
                wait: WaitStrategy::Hybrid,
                ..Default::default()
            })
        })
        .expect("SCHED_FIFO is never fatal with hybrid waiting");
        let item = grant.item("SCHED_FIFO").expect("reported");
        assert_eq!(item.requested, "10");
        assert!(item.granted || !item.detail.is_empty());
    }

    #[test]
    fn an_impossible_fifo_priority_is_refused_with_the_errno() {
        let grant = on_own_thread(|| {
            apply(&RtRequest {
                rt_priority: Some(1000),
                ..Default::default()
            })
        })
        .expect("never fatal");
        let item = grant.item("SCHED_FIFO").expect("reported");
        assert!(!item.granted);
        assert!(item.detail.starts_with("EINVAL: "), "{}", item.detail);
    }

    #[test]
    fn a_timer_slack_request_is_granted() {
        let (grant, slack) = on_own_thread(|| {
            let grant = apply(&RtRequest {
                timer_slack_ns: Some(2_000),
                ..Default::default()
            });
            // SAFETY: PR_GET_TIMERSLACK takes no pointers.
            let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
            (grant, slack)
        });
        let grant = grant.expect("never fatal");
        let item = grant.item("timer slack").expect("reported");
        assert!(item.granted, "{item:?}");
        assert_eq!(slack, 2_000);
    }

    #[test]
    fn the_dma_latency_request_is_reported_either_way() {
        let grant = apply(&RtRequest {
            cpu_dma_latency_us: Some(0),
            ..Default::default()
        })
        .expect("never fatal");
        let item = grant.item("cpu_dma_latency").expect("reported");
        assert_eq!(item.requested, "0 us");
        assert!(!item.detail.is_empty());
        // The file is held exactly when the request was granted.
        assert_eq!(item.granted, grant.holds_cpu_dma_latency());
        drop(grant);
    }

    #[test]
    fn a_negative_dma_latency_is_refused_without_opening_the_device() {
        let grant = apply(&RtRequest {
            cpu_dma_latency_us: Some(-5),
            ..Default::default()
        })
        .expect("never fatal");
        let item = grant.item("cpu_dma_latency").expect("reported");
        assert!(!item.granted);
        assert!(!grant.holds_cpu_dma_latency());
    }

    #[test]
    fn prefaulting_the_stack_is_capped_and_reported() {
        let grant = on_own_thread(|| {
            apply(&RtRequest {
                prefault_stack_bytes: 64 * 1024 * 1024,
                ..Default::default()
            })
        })
        .expect("never fatal");
        let item = grant.item("stack prefault").expect("reported");
        assert!(item.granted);
        assert!(item.detail.contains("capped"), "{}", item.detail);
    }

    #[test]
    fn requests_round_trip_through_serde_with_defaults() {
        let req: RtRequest =
            serde_json::from_str(r#"{"cpu": 1, "wait": "spin"}"#).expect("partial request");
        assert_eq!(req.cpu, Some(1));
        assert_eq!(req.wait, WaitStrategy::Spin);
        assert_eq!(req.rt_priority, None);
        assert!(serde_json::from_str::<RtRequest>(r#"{"cpus": 1}"#).is_err());
    }

    #[test]
    fn errno_text_names_the_error() {
        assert_eq!(errno_text(libc::EPERM), "EPERM: Operation not permitted");
        assert!(errno_text(4095).starts_with("errno 4095: "));
    }
}
