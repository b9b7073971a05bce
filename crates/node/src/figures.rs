//! What every loop measures of itself the same way: its context switches and allocations over
//! the loop, and its timing histograms where no pacer keeps them.

use hil_loop::alloc_count;
use hil_loop::clock::thread_context_switches;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::LoopStats;

/// Started just before a loop runs: what the loop thread did from then on.
#[derive(Debug, Clone, Copy)]
pub struct LoopMeter {
    switches_before: (u64, u64),
}

impl LoopMeter {
    pub fn start() -> Self {
        Self {
            switches_before: thread_context_switches(),
        }
    }

    /// Context switches of this thread since [`LoopMeter::start`]: (voluntary, involuntary).
    pub fn context_switches(&self) -> (u64, u64) {
        let after = thread_context_switches();
        (
            after.0 - self.switches_before.0,
            after.1 - self.switches_before.1,
        )
    }
}

/// The loop's allocations outside and inside iceoryx2 calls, from what the armed loop counted
/// (`None` where the counting allocator is not installed, or the loop never ran).
pub fn allocations(counted: Option<u64>) -> (Option<u64>, Option<u64>) {
    let counted = counted.filter(|_| alloc_count::installed());
    (counted, counted.map(|_| alloc_count::ipc_allocations()))
}

/// Wake-up lateness, period and step time of a loop that no pacer drives (lockstep flat out,
/// a controller woken by its States), kept by the loop itself.
#[derive(Debug)]
pub struct LoopTimes {
    pub wake_late: LatencyHistogram,
    pub period: LatencyHistogram,
    pub step: LatencyHistogram,
}

impl Default for LoopTimes {
    fn default() -> Self {
        Self {
            wake_late: LatencyHistogram::new(),
            period: LatencyHistogram::new(),
            step: LatencyHistogram::new(),
        }
    }
}

impl LoopTimes {
    /// (wake-up lateness, period, step time): the pacer's when it paced the loop, else these.
    pub fn pick<'a>(
        &'a self,
        paced: bool,
        pacer: &'a LoopStats,
    ) -> (
        &'a LatencyHistogram,
        &'a LatencyHistogram,
        &'a LatencyHistogram,
    ) {
        if paced {
            (&pacer.wake_late, &pacer.period, &pacer.step)
        } else {
            (&self.wake_late, &self.period, &self.step)
        }
    }
}
