//! What every loop measures of itself the same way: its context switches and allocations over
//! the loop, and its timing histograms where no pacer keeps them.

use std::time::Duration;

use hil_loop::alloc_count;
use hil_loop::clock::{monotonic_ns, thread_context_switches};
use hil_loop::freshness::Freshness;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::LoopStats;
use hil_loop::rt::RtItem;
use hil_record::report::{ProcessFigures, histogram_map};

use crate::drive::Ended;
use crate::options::NodeOptions;
use crate::recorder::Recorded;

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

/// How a node's loop ended, in the terms every node reports: [`LoopEnd::figures`] makes the
/// [`ProcessFigures`] of it, and the node fills in the figures only it has (its compute, its
/// latency, its failsafes).
pub struct LoopEnd<'a> {
    /// What the node was run with (its sync, its wait, whether to export the histograms).
    pub node: &'a NodeOptions,
    pub ended: Ended,
    /// Loop iterations (plant: steps; controller: commands published).
    pub steps: u64,
    /// The pacer's figures, and whether it paced the loop (else [`LoopTimes`] has them).
    pub pacer: &'a LoopStats,
    pub paced: bool,
    pub times: &'a LoopTimes,
    /// The peer's fresh samples, and the silence after which it is lost.
    pub peer: &'a Freshness,
    pub lost_timeout: Duration,
    /// The peer's samples refused (with the frames its link refused), and lost in gaps.
    pub rejected: u64,
    pub dropped: u64,
    pub meter: LoopMeter,
    pub rt: &'a [RtItem],
    pub transport: &'static str,
    pub recorded: Recorded,
    /// The node's own histograms, exported beside the loop's when asked for.
    pub histograms: &'a [(&'a str, &'a LatencyHistogram)],
}

impl LoopEnd<'_> {
    /// The process figures; those only some nodes have are `None` for the node to fill in.
    pub fn figures(self) -> ProcessFigures {
        let (wake_late, period, step) = self.times.pick(self.paced, self.pacer);
        let (loop_allocations, ipc_allocations) = allocations(self.ended.allocations);
        let histograms = self.node.export_histograms.then(|| {
            let mut all = self.histograms.to_vec();
            all.extend([
                ("gap_ns", self.peer.gaps()),
                ("wake_late_ns", wake_late),
                ("period_ns", period),
                ("step_ns", step),
            ]);
            histogram_map(&all)
        });
        ProcessFigures {
            pid: std::process::id(),
            sync: self.node.sync.to_string(),
            wait: self.node.wait.to_string(),
            steps: self.steps,
            overruns: self.pacer.overruns,
            wake_late_ns: wake_late.summary(),
            period_ns: period.summary(),
            step_ns: step.summary(),
            compute_ns: None,
            latency_ns: None,
            controller_compute_ns: None,
            stale_commands: None,
            stale_states: None,
            late_commands: None,
            late_states: None,
            gap_ns: self.peer.gaps().summary(),
            longest_gap_ns: self.peer.longest_gap(monotonic_ns()),
            lost_timeout_ns: self.lost_timeout.as_nanos() as u64,
            peer_lost: None,
            events: self.recorded.events,
            rejected_samples: self.rejected,
            dropped_samples: self.dropped,
            failsafe_entries: None,
            failsafe_exits: None,
            longest_failsafe_ns: None,
            loop_allocations,
            ipc_allocations,
            context_switches: self.meter.context_switches(),
            dropped_log_rows: self.recorded.dropped_rows,
            rt: self.rt.to_vec(),
            ended: self.ended.how.into(),
            transport: self.transport.into(),
            histograms,
            recording: self.recorded.recording,
        }
    }
}
